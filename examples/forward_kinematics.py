"""Forward kinematics of the thesis robot and a plot of its backbone for a few commands.

    python examples/forward_kinematics.py --out fk.png
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tendonlab import ConstantCurvature  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="forward_kinematics.png", help="figure to write (PNG)")
    parser.add_argument("--quick", action="store_true", help="accepted for the test suite; this example is quick anyway")
    args = parser.parse_args(argv)

    model = ConstantCurvature()                              # 3 cables at 5 mm, 110 mm long, 0-10 mm
    commands = np.array([[0.0, 0.0, 0.0], [0.0, 5.0, 5.0], [0.0, 10.0, 0.0], [10.0, 0.0, 4.0]])
    tips = model.forward(commands)                           # (4, 3) mm, base frame
    back = model.inverse(tips)                               # the canonical commands again
    print("command (mm)        tip x, y, z (mm)            inverse (mm)")
    for d, tip, b in zip(commands, tips, back):
        print(f"{np.round(d, 2)!s:18} {np.round(tip, 3)!s:28} {np.round(b, 3)}")

    fig, (side, top) = plt.subplots(1, 2, figsize=(9, 4.5))
    for d in commands:
        points = model.backbone(d)                           # (K, 3) mm along the backbone
        line, = side.plot(points[:, 0], points[:, 2], label=f"d = {np.round(d, 1).tolist()} mm")
        top.plot(points[:, 0], points[:, 1], color=line.get_color())
        side.plot(*points[-1, [0, 2]], "o", color=line.get_color())
    side.set(xlabel="x (mm)", ylabel="z (mm)", title="Backbone, side view (x-z)")
    top.set(xlabel="x (mm)", ylabel="y (mm)", title="Backbone, top view (x-y)")
    for ax in (side, top):
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    side.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
