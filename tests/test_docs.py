"""Every `harpy ...` command line that README.md and docs/ show a user parses with the CLI's own
parser (in code blocks and inline), and a short one runs. Synopsis lines (with [options] or
placeholders such as DIR) are templates, not command lines, and are left out."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from harpy_bringup.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
HARPY = Path(sys.executable).with_name('harpy')
PLACEHOLDER = re.compile(r'(^|[\s=:/])[A-Z][A-Z_]{1,}\b|\.\.\.|[\[\]|<>]')


def _harpy_lines(candidates: list[str]) -> list[str]:
    lines = [re.split(r'\s+#\s', line.strip())[0].strip() for line in candidates]
    return [line for line in lines if re.match(r'(\.venv/bin/)?harpy\s', line) and not PLACEHOLDER.search(line)]


def command_lines() -> list[tuple[str, str]]:
    """(page, command) for every harpy command line in the pages' code blocks, comments stripped."""
    return sorted({(page.relative_to(REPO).as_posix(), line) for page in PAGES
                   for line in _harpy_lines([line for block in re.findall(r'```[a-z]*\n(.*?)```', page.read_text(),
                                                                           flags=re.S)
                                             for line in block.splitlines()])})


def inline_mentions() -> list[tuple[str, str]]:
    """(page, mention) for every inline `harpy ...` in the pages' prose: a verb and options it names."""
    return sorted({(page.relative_to(REPO).as_posix(), line) for page in PAGES
                   for line in _harpy_lines(re.findall(r'`((?:\.venv/bin/)?harpy [^`]+)`', page.read_text()))})


COMMANDS = command_lines()
MENTIONS = inline_mentions()


def _subparser(parser, verb: str):
    """The subcommand parser of ``verb`` under ``parser`` (argparse keeps them in its subparsers action)."""
    for action in parser._actions:                      # noqa: SLF001 -- argparse has no public accessor
        if hasattr(action, 'choices') and isinstance(action.choices, dict) and verb in action.choices:
            return action.choices[verb]
    return None


@pytest.mark.parametrize('page, mention', MENTIONS, ids=[f'{page}: {mention}' for page, mention in MENTIONS])
def test_a_command_the_prose_names_exists_with_its_options(page, mention):
    # Inline, the prose names a command and its options (`harpy bag recover`, `harpy run --wz`):
    # each verb is one of the CLI's and each --option one that verb takes.
    words = [word for word in shlex.split(mention)[1:] if word != '/']
    options = [word.split('=')[0] for word in words if word.startswith('--')]
    verbs = [word for word in words if not word.startswith('-')]
    parser = _subparser(build_parser(), verbs[0]) if verbs else None
    assert parser is not None, f'{page}: `{mention}` names no harpy verb'
    for word in verbs[1:]:
        parser = _subparser(parser, word) or parser
    known = set(parser._option_string_actions)           # noqa: SLF001
    assert set(options) <= known, f'{page}: `{mention}`: {sorted(set(options) - known)} unknown'


def test_the_pages_show_commands():
    assert len(COMMANDS) >= 14 and any(page == 'README.md' for page, _ in COMMANDS) and len(MENTIONS) >= 20


@pytest.mark.parametrize('page, line', COMMANDS, ids=[f'{page}: {line}' for page, line in COMMANDS])
def test_a_documented_command_line_parses(page, line):
    arguments = shlex.split(line)[1:]
    try:
        build_parser().parse_args(arguments)
    except SystemExit as stop:
        pytest.fail(f'{page}: `{line}` does not parse (exit {stop.code})')


def test_the_readmes_urdf_command_runs(tmp_path):
    line = next(line for page, line in COMMANDS if page == 'README.md' and line.startswith('harpy urdf'))
    done = subprocess.run([str(HARPY), *shlex.split(line)[1:]], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert '<robot' in (tmp_path / 'harpy.urdf').read_text()
