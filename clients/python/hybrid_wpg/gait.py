"""What a script reads from the published sagittal state: when the next step starts and
which foot just landed (the Python twins of ``wpg_footstep::step_starting_next`` and
``wpg_footstep::landing_of``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from .wire import FootPose, SagittalState, Side, Single, WalkState


@dataclass(frozen=True)
class Landing:
    """A foot touching down."""

    #: Number of the step that ended.
    step: int
    #: Tick of the impact.
    tick: int
    #: The foot that landed.
    side: Side
    #: Its pose on the ground.
    pose: FootPose


def step_starting_next(s: SagittalState) -> Optional[int]:
    """Number of the step that starts at the tick after the one ``s`` describes, if one does:
    a command sent before that tick is taken "at the first tick of the step" (how the Rust
    script player places ``at_step`` commands)."""
    if s.phase_ticks == 0 or s.phase_tick < s.phase_ticks:
        return None
    if s.state in (WalkState.Idle, WalkState.LastStep):
        return None
    if s.state is WalkState.Starting and not isinstance(s.support, Single):
        return 1
    return s.step + 1


def landing_of(tick: int, s: SagittalState) -> Optional[Landing]:
    """The landing that the state ``s`` of tick ``tick`` shows, if that tick is an impact (the
    last tick of a single-support phase: the swing foot touches down)."""
    if isinstance(s.support, Single) and s.phase_ticks > 0 and s.phase_tick == s.phase_ticks:
        side = s.support.side.other()
        pose = s.lfoot if side is Side.Left else s.rfoot
        return Landing(step=s.step, tick=tick, side=side, pose=pose)
    return None
