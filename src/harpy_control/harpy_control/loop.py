"""One control tick as ros2_control's controller manager runs it: read, update, write (no ROS).

:class:`ControlLoop` composes a :class:`~harpy_control.hardware.HardwareInterface` and a
:class:`~harpy_control.chain.ControlChain`. Each tick reads the hardware, updates the chain, writes
its command, and measures the loop as a hardware driver reports it, under the same keys
(:class:`harpy_msgs_py.tick_timing.TickTiming`):

- command latency: wall time from the read to the write of the tick (p50, p99);
- late ticks: a write after the tick's deadline, one period of wall time after the tick's wall
  time (in lockstep there is no deadline and no tick is late);
- overruns: ticks that started more than a period after their wall time.

Real-time pacing (:class:`RealtimePacer`): tick k is due at ``origin + k * period / rtf`` of the
steady clock. A loop woken late runs the ticks it owes, at most :data:`MAX_CATCH_UP_TICKS`; beyond
that it drops the rest (each counted as an overrun) instead of spiralling.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from harpy_msgs_py.tick_timing import TickTiming
from harpy_msgs_py.work_timing import WorkTiming

from harpy_control.chain import STAGES, ChainOutput, ControlChain, Estimate
from harpy_control.hardware import HardwareInterface, SensorFrame

READ, WRITE, OBSERVE = 'read', 'write', 'observe'
WORK_STAGES = (READ, *STAGES, WRITE, OBSERVE)
"""Where a tick's time goes: the hardware's read, the chain's stages, its write (with the sim inside:
the physics step), and the observation publishing after it (timed by the node)."""
MAX_CATCH_UP_TICKS = 5
EARLY_TICK_PERIODS = 0.25
"""A wake-up this many periods before a tick's wall time runs it (timers fire about a period apart at
their own phase; flooring would run none, then two back to back)."""


@dataclass
class TickResult:
    """A tick that ran: its sensors, the chain's output, and its wall-clock facts (steady ns)."""

    frame: SensorFrame
    output: ChainOutput
    read_wall_ns: int
    write_wall_ns: int
    deadline_wall_ns: int | None
    """None in lockstep (no deadline)."""

    @property
    def late(self) -> bool:
        return self.deadline_wall_ns is not None and self.write_wall_ns > self.deadline_wall_ns


@dataclass
class PendingTick:
    """A tick read and estimated that waits for the outside planner's footstep (lockstep with
    ``planner_source`` 'topic'): :meth:`ControlLoop.finish` completes it."""

    frame: SensorFrame
    estimate: Estimate
    start_wall_ns: int
    read_wall_ns: int
    deadline_wall_ns: int | None

    @property
    def stamp_ns(self) -> int:
        return self.frame.stamp_ns


class ControlLoop:
    """read -> chain -> write on ``hardware`` (see the module docstring). With ``await_outside_plan``
    (lockstep, planner from a topic) a planning tick stops after its estimate: :meth:`tick` returns a
    :class:`PendingTick`, and :meth:`finish` completes it once the footstep is in."""

    def __init__(self, hardware: HardwareInterface, chain: ControlChain, await_outside_plan: bool = False) -> None:
        self.hardware, self.chain = hardware, chain
        self.await_outside_plan = await_outside_plan
        self.timing = TickTiming()
        self.work = chain.timing = WorkTiming(WORK_STAGES)
        self.ticks = 0

    def tick(self, now_ns: int = 0, deadline_wall_ns: int | None = None) -> TickResult | PendingTick | None:
        """Run one tick on the sensors due by ``now_ns`` (hardware time, ns from the start); None when
        the hardware has none. ``deadline_wall_ns``: the steady time the write must come by."""
        clock = time.monotonic_ns
        start = clock()
        frame = self.hardware.read(now_ns)
        if frame is None:
            return None
        read_wall = clock()
        self.work.add(READ, (read_wall - start) * 1e-9)
        self.timing.sensors_published(frame.stamp_ns // self.hardware.control_period_ns, read_wall)
        estimate = self.chain.estimate(frame.joints, frame.imu, frame.imu_reading_stamp_ns)
        pending = PendingTick(frame, estimate, start, read_wall, deadline_wall_ns)
        if self.await_outside_plan and estimate is not None and estimate.outside_plan_due:
            return pending
        return self.finish(pending)

    def finish(self, pending: PendingTick) -> TickResult:
        """The rest of the tick: the chain's control stages, the write, and the tick's timing."""
        clock = time.monotonic_ns
        frame = pending.frame
        output = self.chain.control(frame.joints, pending.estimate)
        written = clock()
        self.hardware.write(output.command)
        write_wall = clock()
        index = frame.stamp_ns // self.hardware.control_period_ns
        timing = self.timing
        timing.command_received(index, write_wall)
        result = TickResult(frame, output, pending.read_wall_ns, write_wall, pending.deadline_wall_ns)
        timing.tick_stepped(index, index - 1 if result.late else index)
        self.chain.plan_after(output)
        work = self.work
        work.add(WRITE, (write_wall - written) * 1e-9)
        work.tick()
        self.ticks += 1
        return result


class RealtimePacer:
    """Which ticks are due on the steady clock (see the module docstring)."""

    def __init__(self, control_period_ns: int, realtime_factor: float = 1.0) -> None:
        if not realtime_factor > 0.0:
            raise ValueError(f'realtime_factor must be > 0, got {realtime_factor}')
        self.wall_period_ns = control_period_ns / realtime_factor
        self.origin_ns: int | None = None
        self.next_tick = 0
        self.overruns = 0

    def start(self, now_ns: int) -> None:
        """Tick 0 is due at ``now_ns``."""
        self.origin_ns, self.next_tick = now_ns, 0

    def due_ticks(self, now_ns: int) -> list[int]:
        """The ticks to run now, oldest first (each consumed); counts overruns and drops."""
        if self.origin_ns is None:
            self.start(now_ns)
        owed = int((now_ns - self.origin_ns) / self.wall_period_ns + EARLY_TICK_PERIODS) + 1 - self.next_tick
        if owed <= 0:
            return []
        self.overruns += owed - 1
        if owed > MAX_CATCH_UP_TICKS:
            self.next_tick += owed - MAX_CATCH_UP_TICKS
            owed = MAX_CATCH_UP_TICKS
        ticks = list(range(self.next_tick, self.next_tick + owed))
        self.next_tick += owed
        return ticks

    def wall_time_ns(self, tick: int) -> int:
        """Steady time tick ``tick`` is due."""
        return int(self.origin_ns + tick * self.wall_period_ns)

    def deadline_ns(self, tick: int) -> int:
        """Steady time the write of tick ``tick`` must come by: the next tick's wall time."""
        return self.wall_time_ns(tick + 1)
