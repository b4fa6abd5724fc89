"""Start walking, steer −30° then +30°, stop, and print every acknowledgement (`wpg up` running)."""

import argparse
import math
from typing import Callable

from hybrid_wpg import Client, describe_ack
from hybrid_wpg.client import Stream
from hybrid_wpg.wire import GaitState, SagittalState, WalkState


def wait_until(states: "Stream[GaitState]", done: Callable[[SagittalState], bool]) -> GaitState:
    """Consume gait states until ``done`` holds for one; returns it."""
    while True:
        g = next(states)
        if done(g.sagittal):
            return g


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", help="robot name (default: the only one alive)")
    parser.add_argument("--connect", action="append", help="zenoh endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--steps", type=int, default=3, help="steps between two commands")
    args = parser.parse_args()

    with Client(robot=args.robot, connect=args.connect) as client:
        with client.stream("gait_state", timeout=5.0) as states:
            print(describe_ack(client.start()))
            first = wait_until(states, lambda s: s.state is WalkState.Walking).sagittal.step
            print(describe_ack(client.steer(-30.0)))
            wait_until(states, lambda s: s.step >= first + args.steps)
            print(describe_ack(client.steer(30.0)))
            wait_until(states, lambda s: s.step >= first + 2 * args.steps)
            print(describe_ack(client.stop()))
            g = wait_until(states, lambda s: s.state is WalkState.Idle)
    s = g.sagittal
    print(f"standing at tick {g.header.tick} after {s.step} steps: CoM ({s.com_sag[0]:.3f}, "
          f"{s.com_sag[1]:.3f}) m, heading {math.degrees(s.heading):+.1f}°")


if __name__ == "__main__":
    main()
