"""An offline backend: a deterministic rationale from the meta-actions and trajectory statistics.

No model and no network, for CPUs, CI and the embedded demo. It cannot see; it reads the scene off
the motion, and says no more than the motion shows: leaving the straight line to the goal means the
direct way is not the free one, slowing down or stopping means the way ahead is busy or blocked.
"""

import json
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import groupby

from ..facts import TrajectoryFacts
from ..meta_actions import LEFT, STRAIGHT
from .base import Prompt, Reply


@dataclass
class GeometricConfig:
    # Sideways distance from the straight line to the goal beyond which the path counts as a detour, metres.
    detour_m: float = 0.5
    # Mean speed below which the robot counts as stopped, m/s.
    stop_mps: float = 0.1
    # Mean speed below which it counts as slow, m/s.
    slow_mps: float = 0.6


def _side(value: float) -> str:
    return "left" if value > 0 else "right"


class GeometricBackend:
    needs_images = False
    max_concurrency = 1
    retries = 0

    def __init__(self, config: GeometricConfig, segment_m: float) -> None:
        """`segment_m`: the arc length one meta-action covers (the meta-action config's)."""
        self.config = config
        self.segment_m = segment_m
        self.identity = f"geometric:v1:{config.detour_m}:{config.stop_mps}:{config.slow_mps}:{segment_m}"

    def environment(self, facts: TrajectoryFacts) -> str:
        cfg = self.config
        if facts.goal_distance_m < 0.5:
            goal = "The robot is at its goal."
        else:
            bearing = facts.goal_bearing_deg
            where = (
                "straight ahead"
                if abs(bearing) < 10
                else f"{abs(bearing):.0f} degrees to the {_side(bearing)}"
            )
            goal = f"The goal is {facts.goal_distance_m:.1f} m away, {where}."
        if facts.horizon_s == 0:
            return f"{goal} The recording ends here."
        if facts.speed_mps < cfg.stop_mps:
            return f"{goal} The way ahead is not clear to pass yet: the robot has to wait."
        if abs(facts.deviation_m) >= cfg.detour_m:
            return (
                f"{goal} The straight line to it is not the way to go (an obstacle, people or the shape of "
                f"the walkway); the free space lies to the {_side(facts.deviation_m)} of that line."
            )
        busy = " The area ahead may be busy." if facts.speed_mps < cfg.slow_mps else ""
        return f"{goal} The way towards the goal looks free.{busy}"

    def action(self, facts: TrajectoryFacts) -> str:
        cfg = self.config
        if facts.horizon_s == 0:
            return "Stop."
        if facts.speed_mps < cfg.stop_mps:
            return "Stop and wait until the way is clear."
        steps = []
        for label, run in groupby(facts.labels):
            metres = len(list(run)) * self.segment_m
            if label == STRAIGHT:
                steps.append(f"go straight for about {metres:.0f} m")
            else:
                steps.append(f"turn {'left' if label == LEFT else 'right'} over about {metres:.0f} m")
        plan = ", then ".join(steps)
        pace = "slowly" if facts.speed_mps < cfg.slow_mps else "at walking pace"
        reason = (
            f", up to {abs(facts.deviation_m):.1f} m {_side(facts.deviation_m)} of the direct line"
            if abs(facts.deviation_m) >= cfg.detour_m
            else ""
        )
        return f"{plan[0].upper()}{plan[1:]} {pace} ({facts.speed_mps:.1f} m/s){reason}."

    def complete(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]] = ()) -> Reply:
        facts = prompt.facts
        answer = {
            "environment": self.environment(facts),
            "action": self.action(facts),
            "meta_actions": facts.meta_actions_text,
        }
        return Reply(json.dumps(answer))

    def close(self) -> None:
        pass
