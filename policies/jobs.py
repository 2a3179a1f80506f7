"""The independent jobs of an experiment sweep, and where they run.

A job is a plain JSON-ready dict with a ``kind`` and a ``key``; ``run_job(job) -> dict`` runs it
anywhere (this process, a local worker process, a Ray worker) and returns a JSON-ready result.
Kinds:

- ``train``: one training run (``policies.training.train``) into ``run_dir``; a run directory left
  by an interrupted job is resumed from its last checkpoint (``last.pt``), or started again when
  it has none;
- ``eval``: one checkpoint (or ``heuristic``) on one scenario over N episodes with fixed seeds
  (``policies.evaluate.evaluate``);
- ``episodes``: trials of a named scenario with a tactic, a policy and optionally an operator
  script, the first one recorded and drawn as a trajectory plot (the paper's Figs. 5-7).

Executors share one small interface: ``submit(job) -> token``, ``wait(timeout) -> [(token,
result, error)]``, ``close()``. ``InlineExecutor`` runs jobs in this process (``--workers 0``),
``LocalExecutor`` in worker processes, ``RayExecutor`` on a Ray cluster (``--ray ADDRESS``, or
``local`` for a Ray instance started here). Paths in jobs are absolute; on a multi-node Ray
cluster the output directory must be on a file system every node mounts.
"""

from __future__ import annotations

import os
import shutil
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from pathlib import Path
from typing import Any

from policies.evaluate import eval_seed, evaluate, load_drone_policy
from policies.files import replace_atomically
from policies.rollout import EpisodeHooks, EpisodeResult, Observer, run_episode, summarize
from policies.script_operator import make_operator
from policies.stack import DecisionStack
from policies.train_config import config_from
from policies.training import train
from sim_vehicles.errors import UserError
from sim_vehicles.inproc import InprocLink
from sim_vehicles.scenario import load_scenario, scenario_from_mapping

Job = dict[str, Any]


# -- running one job ---------------------------------------------------------------------------


def _scenario(spec):

    return load_scenario(spec) if isinstance(spec, str) else scenario_from_mapping(spec, "job scenario")


def _train(job: Job) -> dict:
    import json

    run_dir = Path(job["run_dir"])
    if (run_dir / "last.pt").exists():
        res = train(None, run_dir, resume=True)  # type: ignore[arg-type]
    else:
        if run_dir.exists():
            shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to keep
        res = train(config_from(job["config"], "job config"), run_dir)
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return {
        "trials": res["trials"],
        "updates": res["updates"],
        "ticks": res["ticks"],
        "train_wall_s": sum_wall(rows),
        "success_rate_all": res["success_rate_all"],
        "success_rate_last_20": res["success_rate_last_20"],
        "train_success": [r["outcome"] == "success" for r in rows],
        "checkpoints": sorted(p.name for p in (run_dir / "checkpoints").glob("trial_*.pt")),
    }


def sum_wall(rows: list[dict]) -> float:
    """Training wall time from the metrics rows (``wall_s`` restarts at 0 when a run is resumed)."""
    total, last = 0.0, 0.0
    for r in rows:
        w = float(r.get("wall_s", 0.0))
        if w < last:
            total += last
        last = w
    return round(total + last, 3)


def _eval(job: Job) -> dict:

    res = evaluate(
        scenario=_scenario(job["scenario"]),
        tactic=job["tactic"],
        policy=job["policy"],
        episodes=int(job["episodes"]),
        seed=int(job["seed"]),
        link="inproc",
    )
    return res


def _episodes(job: Job) -> dict:
    import numpy as np

    # deferred: matplotlib only when a plot is drawn
    from sim_vehicles.plot import Trajectory, plot_trajectory

    sc = _scenario(job["scenario"])
    ai, obs_velocity = load_drone_policy(job["policy"], sc)
    link = InprocLink(sc)
    operator = make_operator(job["script"], sc.params) if job.get("script") else None
    results, first = [], None
    try:
        observer = Observer("tracks", link, sc)
        stack = DecisionStack(sc.params, ai, tactic=job["tactic"], obs_velocity=obs_velocity)
        for i in range(int(job["episodes"])):
            traj = Trajectory(sc.params) if (i == 0 and job.get("plot")) else None
            r = _play(link, stack, observer, eval_seed(int(job["seed"]), i), operator, traj)
            results.append(r)
            if traj is not None:
                first = (traj, r)
    finally:
        link.close()
    out = summarize(results)
    out["outcomes"] = [r.outcome for r in results]
    out["neutralized"] = [r.neutralized for r in results]
    out["allies_lost"] = [r.allies_lost for r in results]
    if first is not None:
        traj, r = first
        title = f"{job.get('title', sc.name)}: {r.outcome} after {r.ticks} ticks"
        png = plot_trajectory(traj, job["plot"], title)
        shrink_png(Path(png))
        out["plot"] = Path(png).name
        out["plot_outcome"] = r.outcome
        out["plot_enemies_neutralized"] = int(r.neutralized)
        out["plot_enemies"] = int(np.stack(traj.enemy_alive).shape[1])
    return out


def shrink_png(path: Path, limit_bytes: int = 250_000) -> None:
    """Re-save a PNG above ``limit_bytes`` with a 64-colour palette (dense trajectory plots)."""
    if path.stat().st_size <= limit_bytes:
        return
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    replace_atomically(path, lambda tmp: small.save(tmp, optimize=True), suffix=".tmp.png")


class _Episode(EpisodeHooks):
    """An experiment's trial: the operator script (if any) applied to the supervision layer before
    each decision, the world's truth recorded for the trajectory plot (if asked)."""

    def __init__(self, link, stack, operator, traj) -> None:
        self.link, self.stack, self.operator, self.traj = link, stack, operator, traj

    def begin(self, tick) -> None:
        if self.operator is not None:
            self.operator.reset()
        if self.traj is not None:
            self.traj.record(self.link.world)

    def before_act(self, tick, tracks) -> None:
        if self.operator is not None:
            self.operator.apply(
                tick.status.tick, tick.t_s, tick.allies.pos_m, self.stack.live_tracks(tracks), self.stack.supervisor
            )

    def after_step(self, tick) -> None:
        if self.traj is not None:
            self.traj.record(self.link.world)


def _play(link, stack, observer, seed: int, operator, traj) -> EpisodeResult:
    """One trial of ``_episodes`` (``policies.episode.run_episode``)."""
    return run_episode(link, stack, observer, seed, hooks=_Episode(link, stack, operator, traj))


KINDS = {"train": _train, "eval": _eval, "episodes": _episodes}


def run_job(job: Job) -> dict:
    """Run one job (any process); the result carries its wall and CPU time and the host that ran it."""
    import warnings

    import torch

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", category=UserWarning)
    t0, c0 = time.perf_counter(), time.process_time()
    out = KINDS[job["kind"]](job)
    out["elapsed_s"] = round(time.perf_counter() - t0, 3)
    out["cpu_s"] = round(time.process_time() - c0, 3)  # the core time, whatever else the machine runs
    out["host"] = os.uname().nodename
    out["pid"] = os.getpid()
    return out


def _run_job_safe(job: Job) -> tuple[dict | None, str | None]:
    """``run_job`` that returns (result, None) or (None, one-line error + traceback)."""
    try:
        return run_job(job), None
    except UserError as exc:
        return None, f"{exc}"
    except Exception as exc:  # a failed job is reported, the sweep keeps going
        return None, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"


# -- executors ---------------------------------------------------------------------------------


class InlineExecutor:
    """Jobs run one at a time in this process (``--workers 0``; debugging, tiny sweeps)."""

    name = "inline"
    slots = 1

    def __init__(self) -> None:
        self._done: list[tuple[int, dict | None, str | None]] = []
        self._n = 0

    def submit(self, job: Job) -> int:
        self._n += 1
        res, err = _run_job_safe(job)
        self._done.append((self._n, res, err))
        return self._n

    def wait(self, timeout: float | None = None) -> list[tuple[int, dict | None, str | None]]:
        out, self._done = self._done, []
        return out

    def close(self) -> None:
        pass


class LocalExecutor:
    """Jobs in ``workers`` local worker processes (spawned, one torch thread each)."""

    name = "local"

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.slots = workers
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
        self._futures: dict[Future, int] = {}
        self._n = 0

    def submit(self, job: Job) -> int:
        self._n += 1
        self._futures[self.pool.submit(_run_job_safe, job)] = self._n
        return self._n

    def wait(self, timeout: float | None = None) -> list[tuple[int, dict | None, str | None]]:
        if not self._futures:
            return []
        done, _ = futures_wait(list(self._futures), timeout=timeout, return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            token = self._futures.pop(f)
            try:
                res, err = f.result()
            except Exception as exc:  # the worker process died
                res, err = None, f"worker failed: {type(exc).__name__}: {exc}"
            out.append((token, res, err))
        return out

    def close(self) -> None:
        for f in self._futures:
            f.cancel()
        self.pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """The same jobs as Ray tasks (one CPU each) on the cluster at ``address`` (``local``: start one)."""

    name = "ray"

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise UserError("--ray: the ray package is not installed (pip install 'hitl-cuas[ray]')") from None
        self.ray = ray
        kwargs: dict[str, Any] = {
            "ignore_reinit_error": True,
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        root = str(Path(__file__).resolve().parent.parent)
        env = {"PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
        if address == "local":
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a local instance reports nothing home
            kwargs["num_cpus"] = workers or 2
            kwargs["runtime_env"] = {"env_vars": env}
            self._own = not ray.is_initialized()
            addr = None
        else:
            addr = address
            self._own = False
        try:
            ray.init(address=addr, **kwargs)
        except Exception as exc:
            raise UserError(
                f"--ray {address}: cannot connect ({type(exc).__name__}: {str(exc).splitlines()[0][:160]})"
            ) from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = max(1, cpus if workers is None else min(workers, cpus) if address == "local" else cpus)
        self._remote = ray.remote(num_cpus=1, max_retries=2)(_run_job_safe)
        self._refs: dict[Any, int] = {}
        self._n = 0

    def submit(self, job: Job) -> int:
        self._n += 1
        self._refs[self._remote.remote(job)] = self._n
        return self._n

    def wait(self, timeout: float | None = None) -> list[tuple[int, dict | None, str | None]]:
        if not self._refs:
            return []
        ready, _ = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        out = []
        for ref in ready:
            token = self._refs.pop(ref)
            try:
                res, err = self.ray.get(ref)
            except Exception as exc:
                res, err = None, f"ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
            out.append((token, res, err))
        return out

    def close(self) -> None:
        for ref in self._refs:
            try:
                self.ray.cancel(ref)
            except Exception:
                pass
        if self._own:
            self.ray.shutdown()


def make_executor(workers: int, ray_address: str | None):
    if ray_address:
        return RayExecutor(ray_address, workers or None)
    if workers < 0:
        raise UserError(f"--workers {workers}: 0 (this process) or more")
    if workers == 0:
        return InlineExecutor()
    return LocalExecutor(workers)
