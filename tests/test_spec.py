"""SPEC strings (one parser, one registry type) and the reproduce steps' declared prerequisites."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tendonlab.cli import main
from tendonlab.control import CONTROLLERS, make_controller
from tendonlab.errors import SpecError
from tendonlab.experiments.reproduce import Context, Step, StepResult, load_steps, plan, reproduce, step_keys
from tendonlab.kinematics import ConstantCurvature
from tendonlab.robots import ROBOTS, make_robot, model_for
from tendonlab.spec import Kind, Option, Registry
from tendonlab.tracking import TRACKERS


def _pair(value: str) -> tuple[int, int]:
    a, sep, b = value.partition("x")
    if not sep:
        raise ValueError("no 'x' between the two numbers")
    return int(a), int(b)


def _toy_factory(argument, options):
    return argument, options


TOY = Registry(
    "toy",
    (
        Kind(
            "t",
            "tendonlab.does_not_exist:factory",
            "a toy kind",
            argument=Option("NAME", help="any name"),
            options=(
                Option("n", int, "a count"),
                Option("x", float, "mm", dest="x_mm"),
                Option("on", bool, "a flag"),
                Option("label", str, "a label"),
                Option("file", Path, "a file"),
                Option("size", _pair, "W x H", metavar="WxH", what="two integers WxH"),
            ),
        ),
        Kind("bare", f"{__name__}:_toy_factory", "no argument, no options"),
    ),
)


# ---------------------------------------------------------------------------- the parser
def test_options_are_converted_by_their_declared_types():
    spec = TOY.parse("t:name?n=3&x=2.5&on&label=a b&file=d/c.json&size=4x5")
    assert spec.kind == "t" and spec.argument == "name" and spec.text == "t:name?n=3&x=2.5&on&label=a b&file=d/c.json&size=4x5"
    assert spec.options == {"n": 3, "x_mm": 2.5, "on": True, "label": "a b", "file": Path("d/c.json"), "size": (4, 5)}
    assert TOY.parse("t?on=0").options == {"on": False}
    assert TOY.parse("t").argument is None and TOY.parse("t:").argument is None


def test_arguments_keep_their_colons_and_urls_their_own_options():
    spec = ROBOTS.parse("bench:socket://127.0.0.1:5020?retries=8&logging=debug&ack_timeout=0.2")
    assert spec.argument == "socket://127.0.0.1:5020?logging=debug"  # pyserial's option, in order, for pyserial
    assert spec.options == {"retries": 8, "ack_timeout": 0.2}
    assert ROBOTS.parse("bench:spy:///dev/ttyUSB0?file=trace.txt").argument == "spy:///dev/ttyUSB0?file=trace.txt"
    assert TRACKERS.parse("natnet:10.0.0.5:1600?tip_marker=2:6").argument == ("10.0.0.5", 1600)
    assert TRACKERS.parse("natnet:10.0.0.5?tip_marker=2:6").options == {"tip_marker": (2, 6)}
    twin = ROBOTS.parse("twin:C:/data/grid.csv?noise=0.1&calibration=cal.json")
    assert (twin.argument, twin.options) == ("C:/data/grid.csv", {"noise_std": 0.1, "calibration": "cal.json"})


def test_unknown_kinds_list_the_valid_ones_with_their_help():
    with pytest.raises(SpecError, match=r"toy SPEC 'q:1': unknown kind 'q'; known kinds: t \(a toy kind\), bare \(no argument"):
        TOY.parse("q:1")
    with pytest.raises(SpecError, match=r"controller SPEC 'nn:x'.*cc \(analytic.*model \(learned.*agent \(a trained RL agent"):
        make_controller("nn:x")
    with pytest.raises(SpecError, match="must be a string"):
        TOY.parse(3)


def test_option_errors_name_the_spec_the_part_and_the_typed_options():
    with pytest.raises(SpecError, match=r"toy SPEC 't\?m=1': unknown option 'm'; options of t: n=<int> \(a count\), x=<float> \(mm\), "
                                        r"on=<flag> \(a flag\), label=<str> .*file=<path> .*size=<WxH> \(W x H\)"):
        TOY.parse("t?m=1")
    with pytest.raises(SpecError, match=r"toy SPEC 't\?n=2.5': option n='2.5' must be an integer"):
        TOY.parse("t?n=2.5")
    with pytest.raises(SpecError, match="option on='maybe' must be a flag"):
        TOY.parse("t?on=maybe")
    with pytest.raises(SpecError, match=r"option size='4' must be two integers WxH: no 'x' between the two numbers"):
        TOY.parse("t?size=4")
    with pytest.raises(SpecError, match="option 'n' needs a value: n=<int>"):
        TOY.parse("t?n")
    with pytest.raises(SpecError, match="option 'n' given twice"):
        TOY.parse("t?n=1&n=2")
    with pytest.raises(SpecError, match="kind 'bare' takes no argument, got 'x'"):
        TOY.parse("bare:x")
    with pytest.raises(SpecError, match=r"robot SPEC 'twin': needs PATH after 'twin:', a dataset path"):
        make_robot("twin")
    with pytest.raises(SpecError, match="argument 'structure9' must be STRUCTURE, one of structure1, structure2, structure3"):
        make_robot("sim:structure9")
    with pytest.raises(SpecError, match=r"option\(s\) \['noise_std'\] given both"):
        make_robot("twin:x.csv?noise=0.1", noise_std=0.2)


# -------------------------------------------------------------------------- the registry
def test_factories_load_only_when_a_kind_is_built():
    assert TOY.parse("t:a").argument == "a"  # parsing never imports the factory
    with pytest.raises(ModuleNotFoundError, match="tendonlab.does_not_exist"):
        TOY.make("t:a")
    assert TOY.make("bare", seed=3) == (None, {"name": "bare", "seed": 3})  # factory(argument, options)


def test_building_cc_imports_neither_torch_nor_gymnasium_nor_other_kinds():
    code = (
        "import sys\n"
        "from tendonlab.control import make_controller\n"
        "from tendonlab.robots import make_robot\n"
        "robot = make_robot('cc')\n"
        "make_controller('cc', robot=robot)\n"
        "print(sorted(m for m in ('torch', 'gymnasium', 'tendonlab.robots.twin', 'tendonlab.robots.bench', "
        "'tendonlab.control.learned', 'tendonlab.control.rl') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_table_entry_resolves_to_a_callable():
    for registry in (ROBOTS, CONTROLLERS, TRACKERS):
        for kind in registry.kinds():
            assert callable(registry.factory(kind)), (registry.what, kind)


def test_model_for_is_the_noise_free_map_of_a_robot_spec():
    assert isinstance(model_for("cc"), ConstantCurvature)
    assert model_for("sim:structure2").cable_radius == pytest.approx(8.0)
    robot = make_robot("cc", seed=1)
    assert robot.name == "cc" and robot.model is not None
    with pytest.raises(SpecError, match="robot SPEC 'bench:socket://127.0.0.1:1'.*no kinematic model"):
        model_for("bench:socket://127.0.0.1:1")


# --------------------------------------------------------------------- reproduce steps
def _step(key: str, needs=(), log=None) -> Step:
    def run(ctx: Context) -> StepResult:
        seen = {need: ctx.artifact(need, "value") for need in needs}
        if log is not None:
            log.append((key, seen))
        return StepResult({"key": key}, artifacts={"value": key.upper()})

    return Step(key=key, title=f"Step {key}", run=run, needs=tuple(needs))


def test_plan_runs_prerequisites_first_and_marks_them():
    steps = [_step("a"), _step("b", ["a"]), _step("c"), _step("d", ["b", "c"])]
    assert [(s.key, asked) for s, asked in plan(steps, ["d"])] == [("a", False), ("b", False), ("c", False), ("d", True)]
    assert [(s.key, asked) for s, asked in plan(steps, ["c", "b"])] == [("a", False), ("b", True), ("c", True)]
    assert [s.key for s, _ in plan(steps)] == ["a", "b", "c", "d"]
    with pytest.raises(ValueError, match=r"unknown step\(s\) \['z'\]; known: \['a', 'b', 'c', 'd'\]"):
        plan(steps, ["z"])
    with pytest.raises(ValueError, match="step 'a' needs 'b', which is not a step listed before it"):
        plan([_step("a", ["b"]), _step("b")])


def test_steps_read_only_what_they_need():
    log: list = []
    ctx = Context(out=Path("."))
    for step in (_step("a", log=log), _step("b", ["a"], log=log)):
        ctx.step = step
        ctx.results[step.key] = step.run(ctx)
    assert log == [("a", {}), ("b", {"a": "A"})]
    ctx.step = _step("c")
    with pytest.raises(RuntimeError, match=r"step 'c' reads 'a', which is not in its needs \[\]"):
        ctx.artifact("a", "value")
    ctx.step = _step("c", ["e"])
    with pytest.raises(RuntimeError, match="step 'e' has not run"):
        ctx.artifact("e", "value")


def test_the_listed_steps_load_and_keep_their_declared_order():
    steps = load_steps()
    assert [s.key for s in steps] == step_keys()
    plan(steps)  # every need is a step listed before it
    needs = {s.key: s.needs for s in steps}
    assert needs["workspace_compare"] == ("dataset_collection",)
    assert needs["sl_following"] == ("dataset_collection", "workspace_compare") and needs["rl_following"] == ("workspace_compare",)


def test_reproduce_only_runs_and_reports_the_prerequisites(tmp_path, caplog):
    out = tmp_path / "rep"
    caplog.set_level("INFO", logger="tendonlab")
    metrics = reproduce(out, quick=True, only=["workspace_compare"], progress=False)
    assert list(metrics) == ["dataset_collection", "workspace_compare"]
    assert "simulated structure 1 (dataset collection step)" == metrics["workspace_compare"]["data"]
    logged = [r.getMessage() for r in caplog.records if r.name == "tendonlab.experiments.reproduce"]
    assert "reproduce: Dataset collection (Algorithm 6, section 5.3) (needed by workspace_compare) ..." in logged
    config = json.loads((out / "config.json").read_text())
    assert config["steps"] == ["dataset_collection", "workspace_compare"] and config["prerequisites"] == ["dataset_collection"]
    assert "Run as a prerequisite of workspace_compare" in (out / "report.md").read_text()


def test_only_lists_the_step_keys_in_its_help(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(key in text for key in step_keys())
