"""Scenario YAML: shipped scenarios load, and every kind of bad value names the key and the file."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim_vehicles.errors import ConfigError
from sim_vehicles.scenario import SCENARIO_NAMES, load_scenario
from sim_vehicles.world import World


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_shipped_scenarios_load_and_run(name):
    sc = load_scenario(name)
    w = World(sc, seed=0)
    lo, hi = sc.allies.count
    assert lo <= w.n_allies <= hi
    assert sc.params.r_gr_m == 3000.0 and sc.params.pr_empd == 0.25  # Table I


def test_counts_of_the_named_scenarios():
    assert World(load_scenario("decoy"), seed=0).n_allies == 5
    assert World(load_scenario("decoy"), seed=0).n_enemies == 3
    w = World(load_scenario("overloaded"), seed=0)
    assert (w.n_allies, w.n_enemies) == (50, 100)


@pytest.mark.parametrize(
    "text, message",
    [
        ("allies:\n  cuont: [1, 2]\n", "allies.cuont: unknown key"),
        ("enemies:\n  count: three\n", "enemies.count: expected a list"),
        ("enemies:\n  count: [1, 'x']\n", "enemies.count[1]: expected an integer"),
        ("params:\n  pr_gr: 1.5\n", "params.pr_gr: 1.5 is outside [0.0, 1.0]"),
        ("params:\n  r_gr_m: -1\n", "params.r_gr_m: -1.0 is outside"),
        ("enemies:\n  plan: sideways\n", "enemies.plan: 'sideways' is not one of"),
        ("enemies:\n  count: [5, 2]\n", "enemies.count: lower bound 5 is above upper bound 2"),
        ("enemies:\n  payload_probs: [0.5, 0.5, 0.5, 0.5]\n", "enemies.payload_probs: must sum to 1"),
        ("params:\n  dt_s: .nan\n", "params.dt_s: expected a finite number"),
        ("speed: 3\n", "speed: unknown key"),
        ("allies: [1, 2]\n", "allies: expected a mapping"),
        ("allies:\n  count: [1, 2\n", "invalid YAML"),
        ("params:\n  pr_gr: !!python/object:os.system ls\n", "invalid YAML"),
    ],
)
def test_bad_scenario_names_the_key_and_file(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    assert message in str(exc.value)
    assert str(path) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_unknown_scenario_name():
    with pytest.raises(ConfigError, match="no such file, and not one of default, decoy, overloaded"):
        load_scenario("nosuch")


@pytest.mark.integration
def test_cli_exits_2_with_one_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("params:\n  pr_gr: 2\n")
    proc = subprocess.run([sys.executable, "-m", "gcs", "sim", "--scenario", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "params.pr_gr" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr
