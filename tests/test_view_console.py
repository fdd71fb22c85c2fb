"""The live console driven headless: its GUI callbacks, fired as a viewer's page fires them, make
exactly the robot calls expected, and a refused command moves nothing."""

from __future__ import annotations

import threading
import types

import numpy as np
import pytest

viser = pytest.importorskip("viser", reason="the console needs the optional extra tendonlab[view]")

from tendonlab.control import make_controller  # noqa: E402
from tendonlab.kinematics import ConstantCurvature  # noqa: E402
from tendonlab.robots import NonIdealities, SimulatedRobot  # noqa: E402
from tendonlab.trajectories import circle_from_model  # noqa: E402
from tendonlab.view import Console, Refused  # noqa: E402

TOL = 1e-9


class RecordingRobot(SimulatedRobot):
    """A noise-free simulated robot that records every command it receives (after the rails
    check, so only what was really sent); ``after_move(k)`` runs after the k-th move."""

    def __init__(self) -> None:
        super().__init__(ConstantCurvature(), NonIdealities.ideal(), name="recording")
        self.calls: list[tuple] = []
        self.after_move = None

    def _move(self, command) -> None:
        super()._move(command)
        self.calls.append(("move", np.round(command, 9).tolist()))
        if self.after_move is not None:
            self.after_move(sum(c[0] == "move" for c in self.calls))

    def _home(self) -> None:
        super()._home()
        self.calls.append(("home",))


def fire(handle, client_id, value=None) -> None:
    """What viser does for a viewer's input: set the value, then call the callbacks."""
    if value is not None:
        handle._impl.value = value
    for callback in list(handle._impl.update_cb):
        callback(viser.GuiEvent(client=None, client_id=client_id, target=handle))


@pytest.fixture
def robot():
    return RecordingRobot()


@pytest.fixture
def console(robot):
    trajectory = circle_from_model(robot.model, points=4)
    c = Console(robot, controller="cc", trajectory=trajectory, port=0, live=False)
    c.holder = 1  # viewer 1 holds control
    yield c
    c.close()


def test_slider_step_canonical_home_send_exactly_these_commands(console, robot):
    p = console.panel
    fire(p.sliders[0], 1, 3.0)
    fire(p.sliders[1], 1, 2.5)
    fire(p.steps[1], 1, "+0.1")
    fire(p.steps[0], 1, "-0.1")
    fire(p.canonical, 1, True)
    fire(p.home, 1, True)
    assert robot.calls == [
        ("move", [3.0, 0.0, 0.0]),
        ("move", [3.0, 2.5, 0.0]),
        ("move", [3.0, 2.6, 0.0]),
        ("move", [2.9, 2.6, 0.0]),
        ("move", [2.9, 2.6, 0.0]),  # already canonical: the smallest cable is at 0
        ("home",),
    ]
    assert [s.value for s in p.sliders] == [0.0, 0.0, 0.0]
    assert [c["kind"] for c in console.commands] == ["move"] * 5 + ["home"]
    assert console.commands[0]["by"] == "viewer 1"


def test_canonical_takes_the_smallest_cable_to_zero(console, robot):
    console.move([3.0, 2.0, 2.5])
    fire(console.panel.canonical, 1, True)
    assert robot.calls[-1] == ("move", [1.0, 0.0, 0.5])


@pytest.mark.parametrize("cable, value, why", [(0, 12.0, "above the rail maximum 10 mm"), (2, -0.5, "below the rail minimum 0 mm"),
                                               (1, float("nan"), "not a finite displacement")])
def test_a_slider_off_the_rails_is_refused_and_moves_nothing(console, robot, cable, value, why):
    fire(console.panel.sliders[cable], 1, value)
    assert robot.calls == []
    assert why in console.message and "refused (viewer 1)" in console.message
    assert console.panel.message.content == console.message
    assert console.panel.sliders[cable].value == 0.0  # back at the command actually sent


def test_a_step_below_zero_is_refused(console, robot):
    fire(console.panel.steps[2], 1, "-0.1")
    assert robot.calls == []
    assert "cable 3: -0.1 mm is below the rail minimum 0 mm" in console.message


def test_only_the_viewer_holding_control_commands(console, robot):
    p = console.panel
    fire(p.sliders[0], 2, 4.0)
    fire(p.home, 2, True)
    assert robot.calls == []
    assert "viewer 2 does not hold control (viewer 1 does)" in console.message
    fire(p.take, 2, True)
    assert console.holder == 2
    fire(p.sliders[0], 2, 4.0)
    fire(p.sliders[0], 1, 5.0)  # viewer 1 now only watches
    assert robot.calls == [("move", [4.0, 0.0, 0.0])]


def test_viewers_share_state_first_one_holds_control(robot):
    with Console(robot, port=0, live=False) as c:
        first = types.SimpleNamespace(client_id=7, gui=c.server.gui)
        second = types.SimpleNamespace(client_id=8, gui=c.server.gui)
        c.panel._connect(first)
        c.panel._connect(second)
        assert c.holder == 7
        assert "You hold control" in c.panel.viewers[7].content
        assert "viewer 7 holds control" in c.panel.viewers[8].content
        fire(c.panel.sliders[0], 7, 1.5)
        assert c.panel.sliders[0].value == 1.5  # the shared slider: every page shows the command
        c.panel._disconnect(first)
        assert c.holder is None
        fire(c.panel.home, 8, True)
        assert robot.calls == [("move", [1.5, 0.0, 0.0])]
        fire(c.panel.take, 8, True)
        fire(c.panel.home, 8, True)
        assert robot.calls[-1] == ("home",)


def test_a_read_only_page_commands_nothing_not_even_the_emergency_stop(robot):
    with Console(robot, controller="cc", port=0, live=False, read_only=True) as c:
        assert all(s.disabled for s in c.panel.sliders) and c.panel.estop.disabled
        for handle, value in [(c.panel.sliders[0], 2.0), (c.panel.home, True), (c.panel.take, True), (c.panel.estop, True),
                              (c.panel.reach, True)]:
            fire(handle, 1, value)
            assert "read-only" in c.message
        assert robot.calls == [] and c.holder is None


def test_reach_sends_the_controllers_command(console, robot):
    target = robot.model.forward(np.array([4.0, 1.0, 0.0]))  # on the reachable surface
    fire(console.panel.target, 1, tuple(target))
    fire(console.panel.reach, 1, True)
    expected = make_controller("cc", robot=robot).predict(target)
    assert len(robot.calls) == 1 and np.allclose(robot.calls[0][1], expected, atol=1e-8)
    assert np.allclose(robot.true_tip(), target, atol=1e-4)  # reachable: the ideal robot gets there
    assert "measured error 0.00 mm after 1 move(s)" in console.message


def test_reach_with_feedback_and_a_far_target(console, robot):
    fire(console.panel.feedback, 1, 2)
    assert console.feedback == 2
    fire(console.panel.target, 1, (12.0, -5.0, 104.0))  # off the surface: corrections follow
    fire(console.panel.reach, 1, True)
    assert 1 <= len(robot.calls) <= 4 and all(c[0] == "move" for c in robot.calls)
    robot.calls.clear()
    fire(console.panel.target, 1, (300.0, 0.0, 0.0))  # far outside the workspace
    fire(console.panel.reach, 1, True)
    assert robot.calls == []
    assert "reachable workspace (limit 10 mm)" in console.message


def test_follow_runs_the_one_loop_through_the_console(console, robot):
    fire(console.panel.follow, 1, True)
    _wait(lambda: console.busy == "")
    commands = make_controller("cc", robot=robot).predict(console.trajectory)
    expected = []
    for d in commands:
        expected += [("home",), ("move", np.round(d, 9).tolist())]
    assert robot.calls == expected + [("home",)]
    assert console.progress == (4, 4)
    assert np.allclose(console.follow_result.tips, robot.model.forward(commands), atol=1e-9)  # noise-free robot
    assert "follow done: 4 targets" in console.message


def test_pause_blocks_other_commands_and_the_emergency_stop_halts_and_homes(console, robot):
    paused = threading.Event()

    def after_move(k):
        if k == 2:  # the second target is reached: pause before the next command
            console.pause(by="test")
            paused.set()

    robot.after_move = after_move
    fire(console.panel.follow, 1, True)
    assert paused.wait(5.0)
    n = len(robot.calls)
    fire(console.panel.sliders[0], 1, 5.0)
    fire(console.panel.home, 1, True)
    fire(console.panel.follow, 1, True)
    assert robot.calls[:n] == robot.calls and len(robot.calls) == n  # nothing sent while the follow is paused
    assert "follow is running" in console.message
    fire(console.panel.estop, 2, True)  # any viewer may stop
    _wait(lambda: console.busy == "")
    assert robot.calls[n:] == [("home",)]
    assert sum(c[0] == "move" for c in robot.calls) == 2
    assert "EMERGENCY STOP by viewer 2" in console.message
    # The stop took control from every viewer: nothing moves until one takes it again.
    assert console.holder is None
    fire(console.panel.sliders[0], 1, 1.0)
    assert robot.calls[-1] == ("home",) and "does not hold control (nobody does)" in console.message
    fire(console.panel.take, 1, True)
    fire(console.panel.sliders[0], 1, 1.0)
    assert robot.calls[-1] == ("move", [1.0, 0.0, 0.0])


def test_stop_halts_the_follow_where_it_is(console, robot):
    robot.after_move = lambda k: console.stop(by="test") if k == 1 else None
    fire(console.panel.follow, 1, True)
    _wait(lambda: console.busy == "")
    assert robot.calls[-1][0] == "move" and sum(c[0] == "move" for c in robot.calls) == 1
    assert "follow halted after 0 of 4 targets" in console.message or "follow halted after 1 of 4" in console.message
    fire(console.panel.home, 1, True)
    assert robot.calls[-1] == ("home",)


def test_a_target_picked_in_the_scene_is_the_workspace_point_nearest_the_click(console, robot):
    _wait(lambda: console.workspace is not None)
    tip = console.workspace[len(console.workspace) // 3]
    eye = tip + np.array([0.0, -400.0, 0.0])
    click = types.SimpleNamespace(client_id=1, ray_origin=tuple(eye * 0.01), ray_direction=(0.0, 1.0, 0.0))
    console.panel._click(click)  # picking is off: nothing happens
    assert console.panel.target.value == (0.0, 0.0, 0.0)
    console.panel.pick.value = True
    console.panel._click(types.SimpleNamespace(**{**vars(click), "client_id": 2}))  # a watching viewer cannot pick
    assert console.panel.target.value == (0.0, 0.0, 0.0) and "viewer 2 does not hold control" in console.message
    console.panel._click(click)
    np.testing.assert_allclose(console.panel.target.value, tip.round(2), atol=0.006)
    np.testing.assert_allclose(console.target, tip, atol=1e-9)
    assert robot.calls == []  # picking only aims; Reach moves
    fire(console.panel.reach, 1, True)
    assert len(robot.calls) == 1 and np.linalg.norm(robot.true_tip() - tip) < 0.05


def test_pause_and_stop_buttons_with_nothing_running(console, robot):
    fire(console.panel.pause, 1, True)
    assert "nothing is running to pause" in console.message
    fire(console.panel.stop, 1, True)
    assert "nothing is running to stop" in console.message
    assert robot.calls == []


def test_refusals_without_a_controller_or_a_trajectory(robot):
    with Console(robot, port=0, live=False) as c:
        with pytest.raises(Refused, match="no controller"):
            c.reach_point([0.0, 0.0, 110.0])
        with pytest.raises(Refused, match="no trajectory"):
            c.follow()
        with pytest.raises(Refused, match="nothing is running"):
            c.stop()
    assert robot.calls == []


def test_show_draws_from_ones_own_loop(robot):
    with Console(robot, port=0, live=False) as c:
        c.show(tip=[1.0, 2.0, 100.0], target=[1.0, 2.0, 103.0], command=[2.0, 0.0, 0.0])
        assert "tip [mm]: 1.00, 2.00, 100.00 · error 3.00 mm to target" in c.panel.readout.content
        assert np.allclose(c.scene._nodes["tip"].position, np.array([1.0, 2.0, 100.0]) * 0.01)
        with pytest.raises(ValueError, match="cable 1: 11 mm is above"):
            c.show(command=[11.0, 0.0, 0.0])
    assert robot.calls == []  # drawing sends nothing


def test_a_bench_console_streams_natnet_and_shows_the_plc():
    """The console on the bench's real code path: PLC over TCP, NatNet stream, status pane."""
    from tendonlab.robots import make_robot
    from tendonlab.virtual.bench import VirtualBench

    with VirtualBench("sim:structure1", seed=3, speed=None, frame_rate=240.0) as bench, \
            make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot, \
            Console(robot, port=0, rate=50.0) as c:
        c.holder = 1
        fire(c.panel.sliders[1], 1, 4.0)
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 4.0, 0.0])
        _wait(lambda: c.tip is not None and np.linalg.norm(c.tip - bench.robot.true_tip()) < 1.0)
        _wait(lambda: c.live.rate_hz() > 100.0)  # the stream's frames, not the page's rate
        _wait(lambda: "state **IDLE**" in c.panel.status.content)
        status = c.panel.status.content
        assert "PLC tendonlab-virtual-plc, protocol 1.2, 3 motors" in status and "limit switches: all open" in status
        assert "0 resends, 0 timeouts" in status
        assert c.model is None and "fit the frame" in c.panel.backbone_note.content
        fire(c.panel.sliders[1], 1, 10.5)
        assert "cable 2: 10.5 mm is above the rail maximum 10 mm" in c.message
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 4.0, 0.0])
        fire(c.panel.estop, 1, True)
        np.testing.assert_allclose(bench.plc.position_mm, 0.0)


def test_the_live_view_streams_while_a_slow_bench_move_runs():
    from tendonlab.robots import make_robot
    from tendonlab.virtual.bench import VirtualBench

    with VirtualBench("sim:structure1", seed=3, speed=4.0, frame_rate=240.0) as bench, \
            make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot, \
            Console(robot, port=0, rate=50.0) as c:
        c.holder = 1
        _wait(lambda: c.frame > 0)
        mover = threading.Thread(target=fire, args=(c.panel.sliders[0], 1, 6.0))  # 1.5 s at 4 mm/s
        mover.start()
        _wait(lambda: c.busy == "jog")
        during = c.frame
        _wait(lambda: c.frame > during + 50 or not mover.is_alive())
        assert c.busy == "jog" and c.frame > during + 50  # 50 new frames shown while the runners still travel
        mover.join()
        np.testing.assert_allclose(bench.plc.position_mm, [6.0, 0.0, 0.0])


def _wait(condition, timeout: float = 10.0) -> None:
    done = threading.Event()
    for _ in range(int(timeout / 0.01)):
        if condition():
            return
        done.wait(0.01)
    raise AssertionError("timed out waiting for the console")


def test_every_input_is_bounded_and_every_failure_reaches_the_page(console, robot):
    n = len(robot.calls)
    fire(console.panel.feedback, 1, 1e9)  # K far beyond the field's maximum
    assert console.feedback == 0 and "feedback K 1000000000.0: must be a whole number of corrective moves from 0 to 50" in console.message
    fire(console.panel.target, 1, (1e300, 0.0, 100.0))
    fire(console.panel.reach, 1, True)
    assert "lies more than 100000 mm from the base" in console.message and len(robot.calls) == n
    # A failure that is not a refusal (a bug, a broken robot) is still told to the page.
    console.home = lambda by="python": (_ for _ in ()).throw(IndexError("index 7 is out of bounds"))
    fire(console.panel.home, 1, True)
    assert "IndexError: index 7 is out of bounds (an error of the console; nothing was sent)" in console.message
    assert len(robot.calls) == n


def test_the_page_lives_under_a_secret_and_only_a_same_origin_page_may_connect(console):
    import asyncio
    import urllib.error
    import urllib.request

    import viser as _viser
    from websockets.asyncio.client import connect

    url = console.url
    port = console.server.get_port()
    secret = url.rstrip("/").rsplit("/", 1)[1]
    assert url == f"http://127.0.0.1:{port}/{secret}/" and len(secret) >= 16
    assert urllib.request.urlopen(url).status == 200  # the page, under its secret
    for path in ("/", "/index.html", "/wrong/"):
        with pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(f"http://127.0.0.1:{port}{path}")
        assert info.value.code == 403
    protocol = f"viser-v{_viser.__version__}"

    async def attempt(path, origin):
        headers = {} if origin is None else {"Origin": origin}
        try:
            async with connect(f"ws://127.0.0.1:{port}{path}", subprotocols=[protocol], additional_headers=headers,
                               open_timeout=5):
                return "open"
        except Exception as exc:  # noqa: BLE001 - the refusal is what is tested
            return getattr(getattr(exc, "response", None), "status_code", type(exc).__name__)

    here = f"http://127.0.0.1:{port}"
    cases = [(f"/{secret}", here),                              # the console's own page
             (f"/{secret}", f"http://localhost:{port}"),        # another name of it: Host differs
             (f"/{secret}", "http://127.0.0.2:8000"),           # a page another local server serves
             (f"/{secret}", "https://example.org"),             # a web site
             ("/", here),                                       # without the secret
             ("/guess", here)]

    async def all_cases():
        return [await attempt(path, origin) for path, origin in cases]

    results = asyncio.run(asyncio.wait_for(all_cases(), 30))
    assert results == ["open", 403, 403, 403, 403, 403]
