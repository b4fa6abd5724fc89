"""Write a robot's reference and joint streams to trajectory.csv, footsteps.csv and joints.csv."""

import argparse
import csv
import threading
import time
from pathlib import Path

from hybrid_wpg import Client
from hybrid_wpg.gait import landing_of
from hybrid_wpg.record import (
    FOOTSTEPS_COLUMNS,
    TRAJECTORY_COLUMNS,
    footstep_row,
    joints_columns,
    joints_row,
    trajectory_row,
)
from hybrid_wpg.wire import CartesianRef, JointState


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", help="robot name (default: the only one alive)")
    parser.add_argument("--connect", action="append", help="zenoh endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--out", type=Path, default=Path("recording"), help="output directory")
    parser.add_argument("--seconds", type=float, help="stop after this long [s] (default: Ctrl-C)")
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    with Client(robot=args.robot, connect=args.connect, user="observer") as client, \
            open(args.out / "trajectory.csv", "w", newline="") as tf, \
            open(args.out / "footsteps.csv", "w", newline="") as ff, \
            open(args.out / "joints.csv", "w", newline="") as jf:
        info = client.robot_info()
        trajectory, footsteps, joints = csv.writer(tf), csv.writer(ff), csv.writer(jf)
        trajectory.writerow(TRAJECTORY_COLUMNS)
        footsteps.writerow(FOOTSTEPS_COLUMNS)
        joints.writerow(joints_columns(info.joint_names))
        lock = threading.Lock()
        counts = {"references": 0, "joint states": 0}

        def on_reference(r: CartesianRef) -> None:
            with lock:
                trajectory.writerow(trajectory_row(r))
                landing = landing_of(r.header.tick, r.sagittal)
                if landing is not None:
                    footsteps.writerow(footstep_row(landing, info.dt))
                counts["references"] += 1

        def on_joints(j: JointState) -> None:
            with lock:
                joints.writerow(joints_row(j))
                counts["joint states"] += 1

        subscriptions = [client.on_reference(on_reference), client.on_joints(on_joints)]
        print(f"recording robot {client.robot} into {args.out}/ (Ctrl-C to stop)")
        try:
            if args.seconds is not None:
                time.sleep(args.seconds)
            else:
                threading.Event().wait()
        except KeyboardInterrupt:
            pass
        for s in subscriptions:
            s.close()
        with lock:
            print(", ".join(f"{n} {what}" for what, n in counts.items()) + " written")


if __name__ == "__main__":
    main()
