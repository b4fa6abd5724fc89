"""Live plot of a walking robot: CoM path and footsteps from above, ZMP reference vs tracked (world y)."""

# Needs the `plot` extra: pip install './clients/python[plot]'.

import argparse
import threading
from collections import deque
from typing import Deque, List, Tuple

import matplotlib

from hybrid_wpg import Client
from hybrid_wpg.gait import Landing, landing_of
from hybrid_wpg.wire import CartesianRef, Side

HISTORY = 3000  # ticks kept on screen (30 s at 100 Hz)


class Recorder:
    """What the plot shows, filled from the reference stream's callback thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.com: Deque[Tuple[float, float]] = deque(maxlen=HISTORY)
        self.lateral: Deque[Tuple[float, float, float, float]] = deque(maxlen=HISTORY)
        self.landings: List[Landing] = []

    def on_reference(self, r: CartesianRef) -> None:
        with self.lock:
            self.com.append((r.com[0], r.com[1]))
            c = r.cart_table
            self.lateral.append((r.header.t, c.zmp_ref[1], c.zmp[1], c.com[1]))
            landing = landing_of(r.header.tick, r.sagittal)
            if landing is not None:
                self.landings.append(landing)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", help="robot name (default: the only one alive)")
    parser.add_argument("--connect", action="append", help="zenoh endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--save", help="no window: record for --seconds, then write this PNG")
    parser.add_argument("--seconds", type=float, default=10.0, help="recording time with --save [s]")
    args = parser.parse_args()
    if args.save:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.animation import FuncAnimation

    rec = Recorder()
    fig, (top, lat) = plt.subplots(1, 2, figsize=(12, 5))
    top.set(title="seen from above (world)", xlabel="x [m]", ylabel="y [m]")
    top.set_aspect("equal", adjustable="datalim")
    com_line, = top.plot([], [], "k-", lw=1, label="CoM")
    left, = top.plot([], [], "bs", label="left foot landings")
    right, = top.plot([], [], "rs", label="right foot landings")
    top.legend(loc="upper left")
    lat.set(title="cart-table model, world y", xlabel="t [s]", ylabel="y [m]")
    ref_line, = lat.plot([], [], "g-", label="ZMP reference")
    zmp_line, = lat.plot([], [], "m-", label="ZMP tracked")
    y_line, = lat.plot([], [], "k--", lw=1, label="CoM")
    lat.legend(loc="upper left")

    def update(_frame: int) -> None:
        with rec.lock:
            com = np.array(rec.com).reshape(-1, 2)
            lateral = np.array(rec.lateral).reshape(-1, 4)
            feet = [(l.side, l.pose.x, l.pose.y) for l in rec.landings]
        com_line.set_data(com[:, 0], com[:, 1])
        for line, side in ((left, Side.Left), (right, Side.Right)):
            line.set_data([x for s, x, _ in feet if s is side], [y for s, _, y in feet if s is side])
        for line, column in ((ref_line, 1), (zmp_line, 2), (y_line, 3)):
            line.set_data(lateral[:, 0], lateral[:, column])
        for ax in (top, lat):
            ax.relim()
            ax.autoscale_view()

    with Client(robot=args.robot, connect=args.connect, user="observer") as client:
        client.on_reference(rec.on_reference)
        fig.suptitle(f"robot {client.robot}")
        if args.save:
            threading.Event().wait(args.seconds)
            update(0)
            fig.savefig(args.save, dpi=100)
            print(f"{len(rec.com)} references, {len(rec.landings)} landings: wrote {args.save}")
        else:
            _animation = FuncAnimation(fig, update, interval=100, cache_frame_data=False)
            plt.show()


if __name__ == "__main__":
    main()
