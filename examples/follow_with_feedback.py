"""Follow a circle on a data twin of the ARM-Lab robot, open loop and with feedback.

The twin answers moves from the measured data (with 0.1 mm of independent tracker noise per
frame, 16 frames averaged per measurement); the controller is the twin's calibrated
constant-curvature model, and feedback corrects each point from the measured tip, accounting
for the noise. Both the measured and the true (noise-free) error are printed.

    python examples/follow_with_feedback.py --data ../shared/data/armlab/measured.csv
"""

from __future__ import annotations

import argparse

from tendonlab import Dataset, calibrate, circle_from_data, follow, make_controller, make_robot
from tendonlab.control.feedback import FeedbackController, jacobian_of


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="../shared/data/armlab/measured.csv", help="measured dataset (ARM-Lab CSV, Parquet, CSV)")
    parser.add_argument("--points", type=int, default=100, help="points on the circle (default 100)")
    parser.add_argument("--quick", action="store_true", help="20 points instead")
    parser.add_argument("--out", default="calibration.json", help="where to write the calibration the controller uses")
    args = parser.parse_args(argv)

    data = Dataset.load(args.data)
    cal = calibrate(data, holdout=0.1)                      # CC model + tracker registration
    cal.save(args.out)
    circle = circle_from_data(data, points=20 if args.quick else args.points)   # tracker frame
    with make_robot(f"twin:{args.data}?noise=0.1", seed=0) as twin:
        open_loop = make_controller(f"cc:{args.out}", robot=twin)
        closed = FeedbackController(open_loop, jacobian_of(open_loop), iterations=3)
        for name, controller in (("open loop", open_loop), ("feedback 3", closed)):
            # Every measurement the mean of 16 tracker frames (their noise falls by 4).
            result = follow(controller, twin, circle, surface="auto", frames=16)
            measured, true = result.summary()["measured_error"], result.summary()["true_error"]
            # A twin with noise knows the tip without it: the true error of the same final commands.
            print(f"{name:11} measured: mean {measured['mean_mm']:.3f} mm to the target, {measured['reachable_mean_mm']:.3f} mm "
                  f"to its nearest reachable point; true: {true['reachable_mean_mm']:.3f} mm to that point")


if __name__ == "__main__":
    main()
