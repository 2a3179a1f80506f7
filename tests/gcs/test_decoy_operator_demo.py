"""The shipped ``decoy-operator`` script records its takeovers as a demonstration: after
``cuas run --scenario decoy --script decoy-operator``, ``cuas trials export`` writes them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gcs.cli import main as cuas
from gcs.store import TrialStore
from policies.demonstrations import load_demonstrations

pytestmark = pytest.mark.integration


def test_the_decoy_operator_run_exports_its_takeovers_as_a_demonstration(tmp_path, capsys):
    rec, out = tmp_path / "runs", tmp_path / "demos.npz"
    cmd = [sys.executable, "-m", "gcs", "run", "--scenario", "decoy", "--seed", "0", "--tactic", "closest"]
    cmd += ["--script", "decoy-operator", "--record", str(rec), "--quiet", "--json"]
    r = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-800:]
    res = json.loads(r.stdout)
    assert res["outcome"] == "success"
    with TrialStore.open(rec) as store:
        tid = res["trial_id"]
        # one span, from the takeovers at tick 5 to the releases (or the trial's end, which comes first)
        assert store.demonstrations(tid) == [{"start_tick": 5, "stop_tick": min(900, res["ticks"])}]
        demo_lines = [(i["tick"], i["command"]) for i in store.interventions(tid) if i["kind"] == "demo"]
        assert demo_lines[0] == (5, "demo start")
        operator_samples = store.sample_counts(tid)["operator"]
    assert cuas(["trials", "export", "--record", str(rec), "--demonstrations", str(out), "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    d = load_demonstrations(out)
    assert exported["samples"] == len(d) > 0
    assert (d.source == "operator").all() and d.human.all() and (d.trial == tid).all()
    # every sample the operator flew is in it: drones 3 (takeover), 4 and 5 (goto), indices 2-4
    assert len(d) == operator_samples
    assert set(np.unique(d.drone).tolist()) == {2, 3, 4} and d.tick.min() >= 5
