"""A method of one's own (docs/extending.md): the example package found by entry point, compared, and checked."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import subprocess
import sys
import sysconfig
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from rsopt import cli_check
from rsopt.cli import build_parser, main
from rsopt.core.errors import InputError
from rsopt.core.methods import make_policy, method_names, parse_variant
from rsopt.experiment.check import Status, check_method, check_methods, passed
from tests.support.paths import ROOT

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

EXAMPLE = ROOT / "examples" / "rsopt-example-method"
HAVE_LIBSUMO = importlib.util.find_spec("libsumo") is not None

#: Methods that each break one rule of the plug point, registered beside the example.
BROKEN = '''
"""Methods that each break one rule of the plug point (tests/experiment/test_extending.py)."""

from rsopt.core.model import Decision, Stop
from rsopt.engines.conformance import FaultyPolicy, case, serve

_BUILT = [0]


class Quiet:
    node_arrival_epochs = False

    def __init__(self, name):
        self.name = name

    def start(self, setup):
        pass

    def decide(self, state, events):
        controls = serve(state)
        return Decision(controls) if controls else None


class DictAnswer(Quiet):
    def decide(self, state, events):
        return {}


class ListStats(Quiet):
    def decide(self, state, events):
        return Decision(serve(state), stats={"picked": [1, 2]})


class ChangesTheView(Quiet):
    def decide(self, state, events):
        object.__setattr__(state, "time", state.time + 1.0)
        return super().decide(state, events)


class Alternating(Quiet):
    """Every other build sends the highest-numbered idle vehicle instead of the lowest."""

    def __init__(self, name):
        super().__init__(name)
        self.flip = _BUILT[0] % 2 == 1
        _BUILT[0] += 1

    def decide(self, state, events):
        controls = {}
        taken = {s.passenger for v in state.vehicles.values() for s in v.plan}
        order = sorted(state.vehicles, reverse=self.flip)
        for j in order:
            v = state.vehicles[j]
            if v.plan:
                continue
            if v.onboard:
                controls[j] = (Stop.drop(v.onboard[0]),)
                continue
            free = [i for i in state.waiting if i not in taken]
            if free and not v.leaving:
                controls[j] = (Stop.pick(free[0]),)
                taken.add(free[0])
        return Decision(controls) if controls else None


def make_dict_answer():
    return DictAnswer("broken-answer")


def make_list_stats():
    return ListStats("broken-stats")


def make_changes_view():
    return ChangesTheView("broken-view")


def make_contract():
    return FaultyPolicy("broken-contract", case("pick-on-board").fault)


def make_alternating():
    return Alternating("broken-random")


def make_takes_anything(**overrides):
    return Quiet("broken-params")


def make_not_a_policy():
    return object()
'''

BROKEN_ENTRY_POINTS = """\
[rsopt.methods]
broken-answer = rsopt_broken_methods:make_dict_answer
broken-stats = rsopt_broken_methods:make_list_stats
broken-view = rsopt_broken_methods:make_changes_view
broken-contract = rsopt_broken_methods:make_contract
broken-random = rsopt_broken_methods:make_alternating
broken-params = rsopt_broken_methods:make_takes_anything
not-a-policy = rsopt_broken_methods:make_not_a_policy
"""


def _distribution(site: Path, name: str, entry_points: str) -> None:
    """A minimal installed distribution in ``site``: what ``importlib.metadata`` reads of one."""
    info = site / f"{name.replace('-', '_')}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(entry_points)


def _example_entry_points() -> str:
    groups = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]["entry-points"]
    return "".join(f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) for g, eps in groups.items())


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The example package (and the broken methods) importable and registered, as ``pip install`` would."""
    site = tmp_path_factory.mktemp("site")
    _distribution(site, "rsopt-example-method", _example_entry_points())
    _distribution(site, "rsopt-broken-methods", BROKEN_ENTRY_POINTS)
    (site / "rsopt_broken_methods.py").write_text(textwrap.dedent(BROKEN))
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(EXAMPLE))
        mp.syspath_prepend(str(site))
        importlib.invalidate_caches()
        yield
    for module in ("rsopt_example_method", "rsopt_broken_methods"):
        sys.modules.pop(module, None)


def test_example_declares_its_entry_point_and_needs_only_rsopt():
    """The example's pyproject registers closest-first in rsopt.methods and depends on rsopt alone."""
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["rsopt.methods"] == {"closest-first": "rsopt_example_method:make"}
    assert project["dependencies"] == ["rsopt"]


def test_example_is_found_by_name(installed):
    """Once installed, closest-first is a method like the shipped ones, built with its defaults."""
    assert "closest-first" in method_names()
    policy = make_policy("closest-first")
    assert policy.name == "closest-first"
    assert policy.parameters == {"max_detour_m": 300.0, "pool": True}


def test_example_takes_its_parameters_as_text(installed):
    """``closest-first:max_detour_m=500+pool=false`` resolves by the fields' types, with a canonical label."""
    v = parse_variant("closest-first:pool=false+max_detour_m=500")
    assert v.canonical == "closest-first:max_detour_m=500+pool=false"
    assert v.parameters == {"max_detour_m": 500.0, "pool": False}


@pytest.mark.parametrize(("text", "message"), [
    ("closest-first:max_detour_m=-1", "closest-first: max_detour_m -1.0 is not a number of meters >= 0"),
    ("closest-first:max_detour=500", "unknown parameter 'max_detour' (did you mean 'max_detour_m'?)"),
    ("closest-first:pool=maybe", "parameter pool: 'maybe' is not true or false"),
])
def test_example_refuses_bad_parameters_in_one_line(installed, text, message):
    """A bad value or name is an InputError naming the parameter."""
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)").replace("?", r"\?")):
        parse_variant(text)


def test_example_passes_check_methods(installed):
    """check_methods passes the example under every engine here (sumo's leaving scenario is skipped for now)."""
    results = check_methods(["closest-first"])["closest-first"]
    assert passed(results), [r.line() for r in results if r.failed]
    ok = {r.case for r in results if r.status is Status.OK}
    assert {"build", "parameters", "builtin: run", "builtin: answers", "builtin: state view",
            "builtin: deterministic", "builtin: scenario leaving-vehicle"} <= ok
    if HAVE_LIBSUMO:
        assert {"sumo: run", "sumo: deterministic", "sumo: scenario two-vehicles"} <= ok


def test_example_runs_in_compare(installed, tmp_path, capsys):
    """``rsopt compare`` runs the example beside gh on grid-11 and tables both."""
    out = tmp_path / "cmp"
    code = main(["compare", "--instance", "grid-11", "--methods", "closest-first,gh", "--seeds", "1",
                 "--end-time", "900", "--warmup", "0", "--out", str(out), "--workers", "1", "--quiet"])
    printed = capsys.readouterr().out
    assert code == 0
    runs = pd.read_csv(out / "runs.csv")
    assert sorted(runs["method"]) == ["closest-first", "gh"]
    assert (runs["status"] == "ok").all() and (runs["served"] > 0).all()
    assert "closest-first" in printed


#: The checks that run the method again and so meet a breach of the run's check too.
OTHER_RUNS = ("builtin: scenario ", "builtin: service guarantees")


@pytest.mark.parametrize(("method", "case", "detail"), [
    ("broken-answer", "builtin: answers", "answered a dict, not None or a Decision"),
    ("broken-stats", "builtin: answers", "Decision.stats['picked'] is a list, not a number or a short string"),
    ("broken-view", "builtin: state view", "the policy changed the time"),
    ("broken-contract", "builtin: run", "policy error: policy 'broken-contract': vehicle"),
    ("broken-random", "builtin: deterministic", "seed 1 twice: passenger row"),
    ("broken-params", "parameters", "an unknown parameter (no_such_parameter_of_rsopt_check=1) was accepted"),
    ("not-a-policy", "build", "factory() returned a value of type object, not a Policy"),
])
def test_check_names_the_rule_a_method_breaks(installed, method, case, detail):
    """Each broken method fails the check of the rule it breaks, saying what it did, and no other check but the
    other runs (the scenarios, the run under service guarantees), which meet the same breach."""
    results = check_method(method, engines=("builtin",))
    failed = {r.case: r.detail for r in results if r.failed}
    assert detail in failed[case]
    assert all(c == case or c.startswith(OTHER_RUNS) for c in failed)


def _command(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rsopt")
    cli_check.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_check_method_command_prints_a_line_per_check(installed, capsys):
    """``rsopt check-method``: ``ok  <case>`` lines and exit 0 for the example, a FAIL line and exit 1 when broken."""
    args = _command(["check-method", "closest-first", "--engine", "builtin"])
    assert cli_check.cmd_check_method(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == ["ok  build", "ok  parameters"]
    assert all(line.startswith("ok  builtin: ") for line in lines[2:]) and len(lines) == 11
    assert "ok  builtin: service guarantees (max wait 120 s, max delay 300 s: " in "\n".join(lines)
    assert cli_check.cmd_check_method(_command(["check-method", "broken-answer", "--engine", "builtin"])) == 1
    fails = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("ok  ")]
    assert fails[0] == "FAIL builtin: answers: t=0 s: answered a dict, not None or a Decision"
    assert all(line.startswith(tuple(f"FAIL {o}" for o in OTHER_RUNS)) for line in fails[1:])


def test_sumo_is_skipped_with_a_line_without_libsumo(installed, monkeypatch, capsys):
    """Without libsumo the sumo checks are one skip line; with nothing else run, the check fails."""
    monkeypatch.setitem(sys.modules, "libsumo", None)  # `import libsumo` now fails as if it were not installed
    assert cli_check.cmd_check_method(_command(["check-method", "closest-first"])) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line for line in lines if not line.startswith("ok  ")] == [
        "skip sumo: the sumo engine cannot run here (import of libsumo halted; None in sys.modules)"]
    results = check_method("closest-first", engines=("sumo",))
    assert [(r.case, r.status) for r in results[2:]] == [("sumo", Status.SKIP), ("runs", Status.FAIL)]


def test_unknown_method_is_an_input_error():
    """check_method of a name no package registers is one InputError listing the known methods."""
    with pytest.raises(InputError, match="unknown method 'no-such-method'; known: .*nearest"):
        check_method("no-such-method")


def _has_command(name: str) -> bool:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return name in sub.choices


def test_rsopt_has_the_check_method_command():
    """``rsopt check-method`` is a subcommand of the rsopt command itself."""
    assert _has_command("check-method")


@pytest.mark.slow
def test_pip_installed_example_passes_rsopt_check_method(tmp_path):
    """A real ``pip install`` of the example into a fresh venv, then ``rsopt check-method closest-first`` there."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # The venv sees this environment's packages (rsopt, numpy, SUMO, ...) without changing this environment.
    (Path(site) / "zz-rsopt-test-parent.pth").write_text(
        f"import site; site.addsitedir({sysconfig.get_paths()['purelib']!r})\n")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", str(EXAMPLE)], check=True)
    # The rsopt under test comes with this environment's site directory (its editable finder or its wheel).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([str(python), "-m", "rsopt.cli", "check-method", "closest-first"], capture_output=True,
                          text=True, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.splitlines()[0] == "ok  build"


SHIPPED = ["nearest", "gh", "gh-paper", "fh-milp", "rhc", "rhc-enum", "rhc-milp", "rhc-paper", "rhc-paper-enum",
           "rhc-paper-milp", "sumo-greedy", "sumo-greedyClosest", "sumo-greedyShared", "sumo-routeExtension"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_method_passes_check(name):
    """The shipped methods keep the plug point's rules under both engines (SUMO's dispatchers skip the built-in one)."""
    results = check_method(name)
    assert passed(results), [r.line() for r in results if r.failed]
