"""The console's screenshot for the docs: a simulated robot paused halfway through a circle.

    python benchmarks/console_screenshot.py [--out docs/console.png]

Runs :class:`tendonlab.view.Console` on ``sim:structure1`` with the ``cc`` controller and a 40-point
circle, follows it and pauses after the 24th target (the backbone bent towards it, the reached
targets green, the error plot filled), then photographs the page in headless Chromium (Debian's
chromium and chromium-driver, through Selenium).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _browser import chromium, until

from tendonlab.robots import make_robot
from tendonlab.trajectories import circle_from_model
from tendonlab.view import Console

CLOSE_NOTICES = """
for (const b of document.querySelectorAll('button')) {
  if ((b.className || '').toString().includes('closeButton')) b.click();
}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "console.png"))
    parser.add_argument("--pause-after", type=int, default=24, help="targets reached before the pause (default 24)")
    args = parser.parse_args()
    robot = make_robot("sim:structure1", seed=0)
    with Console(robot, controller="cc", trajectory=circle_from_model(robot.model, points=40), port=0) as console:
        sent = console.robot.on_command

        def pause_there(kind, command) -> None:
            sent(kind, command)
            if kind == "move" and console.progress[0] >= args.pause_after - 1 and not console.gate.paused:
                console.pause(by="the screenshot script")

        console.robot.on_command = pause_there
        console.follow()
        until("paused", lambda: console.gate.paused, timeout=60)
        time.sleep(3.0)  # the error plot and the live readout fill
        driver = chromium(1400, 950)
        try:
            driver.get(console.url)
            until("showed the live tip", lambda: "tip [mm]:" in driver.find_element("tag name", "body").text)
            time.sleep(12.0)  # software WebGL: let the scene draw
            driver.execute_script(CLOSE_NOTICES)
            time.sleep(1.0)
            driver.save_screenshot(args.out)
        finally:
            driver.quit()
        console.emergency_stop(by="the screenshot script")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
