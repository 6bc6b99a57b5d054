"""The text summary of a bag that ``harpy bag info`` prints."""

from __future__ import annotations

from harpy_bringup.bag.reading import BagInfo
from harpy_bringup.bag.topics import PLOTTED_TYPES


def format_bag_info(info: BagInfo) -> str:
    """The text ``harpy bag info`` prints: a header, one table row per topic, and which topics
    harpy's plots use (the others are listed only)."""
    if info.complete:
        state = 'complete'
    else:
        state = f'INCOMPLETE (recorder did not close the bag): {info.problem}'
    start = f'{info.start_ns * 1e-9:.3f} s' if info.start_ns is not None else '-'
    end = f'{info.end_ns * 1e-9:.3f} s' if info.end_ns is not None else '-'
    where = '(MCAP chunks)' if info.storage == 'mcap' else '(rosbag2 file/message compression)'
    lines = [
        f'bag:         {info.path}',
        f'state:       {state}',
        f'storage:     {info.storage} (rosbag2 version {info.version}), files: {", ".join(info.files)}',
        f'compression: {info.compression} {where}',
        f'duration:    {info.duration_s:.3f} s (first {start}, last {end})',
        f'messages:    {info.message_count}',
        '',
    ]
    name_width = max([len('topic')] + [len(t.name) for t in info.topics])
    type_width = max([len('type')] + [len(t.type) for t in info.topics])
    lines.append(f'{"topic":<{name_width}}  {"type":<{type_width}}  {"count":>8}  {"rate Hz":>9}')
    lines.append(f'{"-" * name_width}  {"-" * type_width}  {"-" * 8}  {"-" * 9}')
    for topic in info.topics:
        rate = f'{topic.rate_hz:9.1f}' if topic.rate_hz is not None else f'{"-":>9}'
        lines.append(f'{topic.name:<{name_width}}  {topic.type:<{type_width}}  {topic.count:>8}  {rate}')
    plotted = [t.name for t in info.topics if PLOTTED_TYPES.get(t.name) == t.type and t.count]
    lines.append('')
    lines.append(f'plotted by harpy bag plot: {", ".join(plotted) or "none"}; other topics are listed only')
    return '\n'.join(lines)
