"""Benchmark warpcage against other cage generators on real meshes.

Usage::

    python scripts/benchmark.py [--cases FILE] [--out DIR] [--methods M [M ...]] [--timeout S]
                                [--cases-only NAME,...] [--repeats N] [--sources REV]
                                [--fresh-kernel-cache]
    python scripts/benchmark.py --render DIR

A case is a model file in the models folder and a target cage face count; the default case file,
``scripts/bench_cases.json``, stands in for the models of Table 1 of Toth and Kunkli (2018). The
models folder is ``$WARPCAGE_MODELS``, by default ``../shared/models`` from the repository root.

Methods (``--methods``, default: every one that is installed here):

``warpcage-cpu``, ``warpcage-cuda``
    :func:`warpcage.generate_cage` on Warp's CPU device, and on ``cuda:0`` when Warp sees a CUDA
    device.
``nested_cages``
    Sacht et al. (2015), pip package ``nested-cages``: ``nested_cages.nested_cages(V, F,
    num_faces=[n])``, which returns one ``(V, F)`` cage per level asked.
``lazy_cage``
    ``gpytoolbox.copyleft.lazy_cage(V, F, num_faces=n)`` (Sellan et al. 2023), with its defaults.

Every (case, method) pair runs in fresh subprocesses of this script (``--worker``), each under
``--timeout`` seconds, so that a crash, hang or exception of one method is recorded and the run
goes on:

warm
    Imports, loads the model and runs the method once untimed (for warpcage this also fills Warp's
    kernel cache), then times ``--repeats`` more runs in the same process; the warm time is the
    fastest of them (the median and the process's CPU time are kept too). The cage of the last run
    is then checked (below).
cold
    A fresh process, timed from its spawn to the end of one run: interpreter start, imports,
    loading the model and the run. It follows the warm process, so Warp's kernel cache is filled
    (``--fresh-kernel-cache`` gives it an empty one, to include compiling). The peak memory reported
    is this process's ``ru_maxrss`` taken right after the run (for CUDA also the high-water mark of
    Warp's memory pool).

The workers import warpcage from a copy of the package taken when the run starts (``--sources``:
the working tree by default, or the files of a git revision such as ``HEAD``), so that edits made
during a long run do not mix versions; the sources' hash is stamped on every record.

Every cage is checked the same way, whatever made it: validity by :func:`warpcage.audit.audit_cage`,
the distance from each model vertex to the cage surface (closest points by
:func:`warpcage.queries.nearest_on` on the CPU) relative to the model's bounding-box diagonal, and
the ratio of the cage's volume to the model's.

Written to ``--out`` (default ``docs/benchmarks/<machine tag>``, the tag being ``cpu`` without a CUDA
device): ``results.json`` (machine information and every raw record; rewritten after each pair, so
an interrupted run keeps what it finished), ``results.md`` (the tables, with each method's warm time
as a multiple of warpcage's within the same case and run) and ``chart.png`` (warm times, log
scale). ``--render DIR`` rebuilds the last two from ``DIR/results.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import git_output, machine_info, models_folder  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASES = REPO_ROOT / "scripts" / "bench_cases.json"
METHODS = ("warpcage-cpu", "warpcage-cuda", "nested_cages", "lazy_cage")
REFERENCE_METHODS = ("warpcage-cpu", "warpcage-cuda")  # the ratio columns divide by these
STAGES = ("load", "decimate", "bvh", "offset", "resolve", "tighten", "verify", "fallback", "verify_fallback", "total")
ERROR_TAIL_CHARS = 3000


# --------------------------------------------------------------------------------------------------
# cases and methods


def load_cases(path: Path, only: str | None = None) -> list[dict]:
    """Read and check a case file.

    Parameters
    ----------
    path : Path
        JSON file: ``{"cases": [{"name", "model", "faces", ...}, ...]}`` (a bare list also works).
        Extra keys (``paper_model``, ``note``, ...) are kept in the records.
    only : str, optional
        Comma-separated case names to keep, in the file's order.

    Returns
    -------
    list of dict
    """
    data = json.loads(Path(path).read_text())
    cases = data["cases"] if isinstance(data, dict) else data
    for case in cases:
        missing = [key for key in ("name", "model", "faces") if key not in case]
        if missing:
            raise SystemExit(f"benchmark: case {case} in {path} lacks {', '.join(missing)}")
        if int(case["faces"]) < 4:
            raise SystemExit(f"benchmark: case {case['name']}: 'faces' must be at least 4")
    names = [case["name"] for case in cases]
    if len(set(names)) != len(names):
        raise SystemExit(f"benchmark: duplicate case names in {path}")
    if only:
        wanted = [name.strip() for name in only.split(",") if name.strip()]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            raise SystemExit(f"benchmark: unknown case(s) {', '.join(unknown)}; the file has {', '.join(names)}")
        cases = [case for case in cases if case["name"] in wanted]
    return cases


def probe_environment() -> dict:
    """What the worker interpreter has: Warp and its devices, and which peers import.

    Run in a subprocess so that this process stays free of Warp.
    """
    code = r"""
import importlib.util, json, os, sys
info = {"warp": None, "cuda": [], "nested_cages": importlib.util.find_spec("nested_cages") is not None,
        "lazy_cage": False}
try:
    import warp as wp
    wp.config.quiet = True
    wp.init()
    info["warp"] = wp.config.version
    info["cuda"] = [{"name": d.name, "alias": d.alias, "total_memory": int(d.total_memory)}
                    for d in wp.get_cuda_devices()]
except Exception as exc:
    info["warp_error"] = repr(exc)
try:
    import gpytoolbox.copyleft
    info["lazy_cage"] = hasattr(gpytoolbox.copyleft, "lazy_cage")
except Exception as exc:
    info["gpytoolbox_error"] = repr(exc)
sys.stdout.write(json.dumps(info) + "\n")
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"benchmark: probing the environment failed:\n{done.stderr[-ERROR_TAIL_CHARS:]}")
    return json.loads(lines[-1])


def available_methods(env: dict) -> dict[str, bool]:
    """Which of :data:`METHODS` can run here, from :func:`probe_environment`."""
    return {
        "warpcage-cpu": env["warp"] is not None,
        "warpcage-cuda": env["warp"] is not None and bool(env["cuda"]),
        "nested_cages": bool(env["nested_cages"]),
        "lazy_cage": bool(env["lazy_cage"]),
    }


def source_fingerprint(frozen: Path | None = None) -> str:
    """Short hash of the package's Python sources that the workers import.

    Parameters
    ----------
    frozen : Path, optional
        A copy made by :func:`freeze_sources`; default the repository's ``warpcage/`` and
        ``kernels/`` as they are now (stamped on every record: the working tree may change while a
        long run goes on).
    """
    if frozen:  # named as in the repository, so that an unchanged copy has the repository's hash
        files = [(re.sub(r"^warpcage/kernels/", "kernels/", path.relative_to(frozen).as_posix()), path)
                 for path in (frozen / "warpcage").rglob("*.py")]
    else:
        files = [(path.relative_to(REPO_ROOT).as_posix(), path)
                 for folder in ("warpcage", "kernels") for path in (REPO_ROOT / folder).rglob("*.py")]
    digest = hashlib.sha1()
    for name, path in sorted(files):
        digest.update(name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def freeze_sources(folder: Path, revision: str = "worktree") -> Path:
    """Copy the package into ``folder/warpcage`` (with ``kernels`` inside it, as installed).

    The workers put ``folder`` first on ``PYTHONPATH``, so the whole run measures this one version
    even if the working tree changes meanwhile.

    Parameters
    ----------
    folder : Path
        An empty folder.
    revision : str
        ``"worktree"``: the files as they are now; else a git revision (``HEAD``, a commit, a tag),
        taken with ``git archive``.
    """
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    source = REPO_ROOT
    if revision != "worktree":
        import io
        import tarfile

        done = subprocess.run(["git", "-C", str(REPO_ROOT), "archive", "--format=tar", revision, "warpcage", "kernels"],
                              capture_output=True, timeout=120)
        if done.returncode != 0:
            raise SystemExit(f"benchmark: git archive {revision} failed: {done.stderr.decode().strip()}")
        source = folder / "archive"
        with tarfile.open(fileobj=io.BytesIO(done.stdout)) as archive:
            archive.extractall(source, filter="data")
    shutil.copytree(source / "warpcage", folder / "warpcage", ignore=skip)
    shutil.copytree(source / "kernels", folder / "warpcage" / "kernels", ignore=skip, dirs_exist_ok=True)
    return folder


def machine_tag(env: dict) -> str:
    """``cpu`` without CUDA, else a slug of the first GPU's name (``nvidia-h100-80gb-hbm3``)."""
    if not env.get("cuda"):
        return "cpu"
    return re.sub(r"[^a-z0-9]+", "-", env["cuda"][0]["name"].lower()).strip("-") or "cuda"


# --------------------------------------------------------------------------------------------------
# worker side: one method on one case, in its own process


def _claim_stdout():
    """Keep the real stdout for JSON lines and send fd 1 to stderr, so that what native libraries
    print cannot mix into the records."""
    sys.stdout.flush()
    channel = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return channel


def load_model(path: Path):
    """``(V, F)`` of a mesh file as float64 and int64 arrays, read the same way for every method."""
    import numpy as np
    import trimesh

    mesh = trimesh.load(str(path), process=False, force="mesh")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def make_runner(method: str):
    """Import ``method`` and return ``run(V, F, faces) -> (cage_V, cage_F, extra)``.

    ``extra`` is a dict of what the method tells about its run (for warpcage: its report's
    per-stage seconds, strategy and verdict).
    """
    import numpy as np

    if method.startswith("warpcage-"):
        import warp as wp

        wp.config.quiet = True
        import warpcage

        wp.init()
        device = "cpu" if method == "warpcage-cpu" else "cuda:0"

        def run(V, F, faces):
            result = warpcage.generate_cage(V, F, faces=faces, device=device)
            cage_V, cage_F = result.numpy()
            report = result.report
            extra = {
                "self_valid": bool(result.valid),
                "strategy": report.strategy,
                "status": report.status,
                "stages": dict(report.seconds),
                "attempts": [{"strategy": a["strategy"], "valid": a["valid"],
                              "seconds": round(sum(a["seconds"].values()), 4)}
                             for a in report.attempts],
                "initial_cage": {k: report.initial_cage.get(k) for k in ("vertices", "faces", "target_faces")},
                "resolve": {k: v for k, v in report.resolve.items() if isinstance(v, (int, float, str, bool))},
                "device": report.device,
            }
            return cage_V, cage_F, extra

        return run

    if method == "nested_cages":
        import nested_cages

        def run(V, F, faces):
            levels = nested_cages.nested_cages(np.asfortranarray(V, dtype=np.float64),
                                               np.asfortranarray(F, dtype=np.int32), num_faces=[int(faces)])
            cage_V, cage_F = levels[0]  # one (V, F) per level asked; one level here
            return np.asarray(cage_V), np.asarray(cage_F), {"levels": len(levels)}

        return run

    if method == "lazy_cage":
        from gpytoolbox.copyleft import lazy_cage

        def run(V, F, faces):
            cage_V, cage_F = lazy_cage(V, F.astype(np.int32), num_faces=int(faces))
            if cage_V is None:
                raise RuntimeError("lazy_cage returned no cage")
            return np.asarray(cage_V), np.asarray(cage_F), {}

        return run

    raise ValueError(f"unknown method {method!r}")


def evaluate_cage(cage_V, cage_F, model_V, model_F) -> dict:
    """The checks applied to every method's cage alike.

    Parameters
    ----------
    cage_V, cage_F : arrays
        The cage.
    model_V, model_F : arrays
        The model as read from its file.

    Returns
    -------
    dict
        ``audit`` (:func:`warpcage.audit.audit_cage`), ``model_to_cage_max`` / ``_mean`` (distance
        from each model vertex to the cage surface), ``cage_to_model_max`` / ``_mean`` (from each
        cage vertex to the model surface), both relative to the model's bounding-box diagonal, and
        ``volume_ratio`` (signed cage volume over model volume).
    """
    import numpy as np
    import trimesh
    import warp as wp

    wp.config.quiet = True
    from warpcage.audit import audit_cage
    from warpcage.device import device_mesh
    from warpcage.queries import nearest_on

    cage_V = np.asarray(cage_V, dtype=np.float64).reshape(-1, 3)
    cage_F = np.asarray(cage_F, dtype=np.int64).reshape(-1, 3)
    if len(cage_F) == 0:
        return {"audit": {"valid": False, "empty": True}}
    tic = time.perf_counter()
    audit = audit_cage(cage_V, cage_F, model_V, model_F)
    audit_seconds = time.perf_counter() - tic

    used = model_V[np.unique(model_F)]
    diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    with wp.ScopedDevice("cpu"):
        nearest_cage, _, _ = nearest_on(device_mesh(cage_V, cage_F), used, with_sign=False)
        nearest_model, _, _ = nearest_on(device_mesh(model_V, model_F), cage_V, with_sign=False)
    to_cage = np.linalg.norm(used - nearest_cage, axis=1) / diagonal
    to_model = np.linalg.norm(cage_V - nearest_model, axis=1) / diagonal
    exposed = ~_buried(model_V, model_F, np.unique(model_F), diagonal)
    model_volume = trimesh.Trimesh(model_V, model_F, process=False).volume
    cage_volume = trimesh.Trimesh(cage_V, cage_F, process=False).volume
    return {
        "audit": audit,
        "audit_seconds": round(audit_seconds, 3),
        "model_to_cage_max": float(to_cage.max()),
        "model_to_cage_mean": float(to_cage.mean()),
        # the same over the vertices that lie inside no other part of the model (all of them, for
        # a model of one closed part or an open one): any cage of the union stands far from the rest
        "model_to_cage_max_exposed": float(to_cage[exposed].max()) if exposed.any() else None,
        "cage_to_model_max": float(to_model.max()),
        "cage_to_model_mean": float(to_model.mean()),
        "volume_ratio": float(cage_volume / model_volume) if model_volume else None,
    }


def _buried(model_V, model_F, used, diagonal: float):
    """Per vertex ``used`` of the model: whether it lies inside another part of a closed model (a
    point just off the surface along the vertex normal is inside the model by its winding number)."""
    import numpy as np
    import trimesh
    import warp as wp
    from warpcage.device import device_mesh
    from warpcage.queries import nearest_on

    normals = trimesh.Trimesh(model_V, model_F, process=False).vertex_normals[used]
    with wp.ScopedDevice("cpu"):
        model = device_mesh(model_V, model_F, winding=True)
        _, _, inside = nearest_on(model, np.asarray(model_V)[used] + 1e-4 * diagonal * normals, with_sign=True,
                                  normals=False)
    return inside


def _cpu_seconds() -> float:
    """User plus system CPU time of this process so far, all threads together."""
    times = os.times()
    return times.user + times.system


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _gpu_memory_mb(method: str) -> float | None:
    if method != "warpcage-cuda":
        return None
    try:
        import warp as wp

        if wp.is_mempool_enabled("cuda:0"):
            return wp.get_mempool_used_mem_high("cuda:0") / 1024.0**2
    except Exception:
        pass
    return None


def worker_main(args) -> int:
    """Run one method on one case and write JSON lines: progress, then the record or the error."""
    import traceback

    channel = _claim_stdout()

    def emit(**fields):
        channel.write(json.dumps(fields) + "\n")
        channel.flush()

    case = json.loads(args.case)
    try:
        tic = time.perf_counter()
        run = make_runner(args.worker)
        import_seconds = time.perf_counter() - tic
        tic = time.perf_counter()
        model_V, model_F = load_model(Path(args.models) / case["model"])
        if case.get("input_faces"):  # the model decimated first, the same for every method (untimed)
            from warpcage.decimate import decimate
            from warpcage.mesh import clean_mesh

            model_V, model_F = decimate(*clean_mesh(model_V, model_F)[:2], int(case["input_faces"]))
        load_seconds = time.perf_counter() - tic
        record = {"mode": args.mode, "import_s": import_seconds, "load_s": load_seconds,
                  "model_vertices": len(model_V), "model_faces": len(model_F)}

        if args.mode == "cold":
            tic = time.perf_counter()
            cage_V, cage_F, extra = run(model_V, model_F, case["faces"])
            record["run_s"] = time.perf_counter() - tic
            record["cold_s"] = time.time() - args.spawned
            record["cold_cpu_s"] = _cpu_seconds()
        else:
            tic = time.perf_counter()
            run(model_V, model_F, case["faces"])
            record["first_run_s"] = time.perf_counter() - tic
            emit(event="first_run", seconds=record["first_run_s"])
            times, cpu_times, stages = [], [], []
            for _ in range(args.repeats):
                tic, cpu_tic = time.perf_counter(), _cpu_seconds()
                cage_V, cage_F, extra = run(model_V, model_F, case["faces"])
                times.append(time.perf_counter() - tic)
                cpu_times.append(_cpu_seconds() - cpu_tic)
                stages.append(extra.get("stages"))
            best = min(range(len(times)), key=times.__getitem__)
            record["warm_runs_s"], record["warm_cpu_runs_s"] = times, cpu_times
            record["warm_s"], record["warm_cpu_s"] = times[best], cpu_times[best]
            record["warm_median_s"] = statistics.median(times)
            if stages[best] is not None:
                extra["stages"] = stages[best]  # the stages of the run reported
                extra["stages_runs"] = stages
        record["peak_rss_mb"] = _peak_rss_mb()
        record["gpu_mem_high_mb"] = _gpu_memory_mb(args.worker)
        record["cage_vertices"], record["cage_faces"] = int(len(cage_V)), int(len(cage_F))
        if "warpcage" in sys.modules:
            record["warpcage_module"] = sys.modules["warpcage"].__file__
        record["method_info"] = extra
        if args.evaluate:
            record["evaluation"] = evaluate_cage(cage_V, cage_F, model_V, model_F)
        emit(event="result", record=record)
        return 0
    except BaseException as exc:  # the parent records whatever went wrong, then goes on
        emit(event="error", error=f"{type(exc).__name__}: {exc}"[:ERROR_TAIL_CHARS],
             traceback=traceback.format_exc()[-ERROR_TAIL_CHARS:])
        return 1


# --------------------------------------------------------------------------------------------------
# parent side: run the workers, collect and write


def run_worker(method: str, mode: str, case: dict, args, evaluate: bool, env_extra: dict | None = None) -> dict:
    """Run one worker subprocess under the timeout.

    Returns
    -------
    dict
        ``status`` ("ok", "error", "crash" or "timeout"), ``wall_s`` (spawn to exit), the worker's
        ``record`` when it finished, its last ``progress`` line, and on failure the error and the
        tail of its stderr.
    """
    env = dict(os.environ, **(env_extra or {}))
    if args.frozen:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(args.frozen), env.get("PYTHONPATH")]))
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryFile("w+") as errors:
        spawned = time.time()
        command = [sys.executable, str(Path(__file__).resolve()), "--worker", method, "--mode", mode,
                   "--case", json.dumps(case), "--models", str(models_folder()), "--spawned", repr(spawned),
                   "--repeats", str(args.repeats)] + (["--evaluate"] if evaluate else [])
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=errors, text=True, env=env,
                                   start_new_session=True)
        timed_out = False
        try:
            out, _ = process.communicate(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
            os.killpg(process.pid, signal.SIGKILL)  # the worker's own process group
            out, _ = process.communicate()
        wall = time.time() - spawned
        errors.seek(0)
        stderr_tail = errors.read()[-ERROR_TAIL_CHARS:]

    events = []
    for line in out.splitlines():
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    outcome = {"mode": mode, "wall_s": wall, "returncode": process.returncode,
               "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)]}
    progress = [e for e in events if e.get("event") == "first_run"]
    if progress:
        outcome["first_run_s"] = progress[-1]["seconds"]
    result = [e for e in events if e.get("event") == "result"]
    failure = [e for e in events if e.get("event") == "error"]
    if timed_out:
        outcome.update(status="timeout", error=f"no result within {args.timeout:g} s", stderr_tail=stderr_tail)
    elif result and process.returncode == 0:
        outcome.update(status="ok", record=result[-1]["record"])
    elif failure:
        outcome.update(status="error", error=failure[-1]["error"], traceback=failure[-1]["traceback"],
                       stderr_tail=stderr_tail)
    else:
        code = process.returncode
        reason = f"killed by signal {-code} ({signal.Signals(-code).name})" if code < 0 else f"exit code {code}"
        outcome.update(status="crash", error=f"worker died without a result: {reason}", stderr_tail=stderr_tail)
    return outcome


def benchmark_pair(case: dict, method: str, args, log) -> dict:
    """Warm and cold runs of one method on one case, summarized into one record."""
    record = {"case": case["name"], "method": method, "case_spec": case, "source": source_fingerprint(args.frozen)}
    env_extra = {}
    if args.fresh_kernel_cache and method.startswith("warpcage-"):
        env_extra["WARP_CACHE_PATH"] = tempfile.mkdtemp(prefix="warpcage-bench-kernels-")

    log(f"[{case['name']}] {method}: warm run ...")
    warm = run_worker(method, "warm", case, args, evaluate=True)
    record["warm"] = warm
    log(f"[{case['name']}] {method}: warm {warm['status']} ({warm['wall_s']:.1f} s wall)"
        + (f": {warm.get('error')}" if warm["status"] != "ok" else ""))
    if warm["status"] == "ok" or "first_run_s" in warm:
        # a method that finished at least one run gets its cold run (and, lacking it, the checks there)
        log(f"[{case['name']}] {method}: cold run ...")
        cold = run_worker(method, "cold", case, args, evaluate=warm["status"] != "ok", env_extra=env_extra)
        log(f"[{case['name']}] {method}: cold {cold['status']} ({cold['wall_s']:.1f} s wall)"
            + (f": {cold.get('error')}" if cold["status"] != "ok" else ""))
    else:
        cold = {"mode": "cold", "status": "skipped", "error": "the warm run finished no run"}
    record["cold"] = cold
    if env_extra:
        record["kernel_cache"] = "fresh"
    record.update(summarize(warm, cold))
    return record


def summarize(warm: dict, cold: dict) -> dict:
    """The flat fields of the tables, from the warm and cold outcomes of one pair."""
    w, c = warm.get("record") or {}, cold.get("record") or {}
    status = warm["status"] if warm["status"] != "ok" else cold["status"]
    evaluation = w.get("evaluation") or c.get("evaluation") or {}
    audit = evaluation.get("audit", {})
    source = w or c
    info = source.get("method_info", {})
    summary = {
        "status": status,
        "error": warm.get("error") or cold.get("error"),
        "warm_s": w.get("warm_s"),
        "warm_cpu_s": w.get("warm_cpu_s"),
        "warm_median_s": w.get("warm_median_s"),
        "first_run_s": w.get("first_run_s", warm.get("first_run_s")),
        "cold_s": c.get("cold_s"),
        "cold_cpu_s": c.get("cold_cpu_s"),
        "peak_mb": c.get("peak_rss_mb", w.get("peak_rss_mb")),
        "gpu_mem_high_mb": c.get("gpu_mem_high_mb", w.get("gpu_mem_high_mb")),
        "cage_vertices": source.get("cage_vertices"),
        "cage_faces": source.get("cage_faces"),
        "valid": audit.get("valid") if audit else None,
        "audit": audit or None,
        "model_to_cage_max": evaluation.get("model_to_cage_max"),
        "model_to_cage_mean": evaluation.get("model_to_cage_mean"),
        "cage_to_model_max": evaluation.get("cage_to_model_max"),
        "cage_to_model_mean": evaluation.get("cage_to_model_mean"),
        "volume_ratio": evaluation.get("volume_ratio"),
        "model_faces": source.get("model_faces"),
    }
    if w and c and (w.get("cage_vertices"), w.get("cage_faces")) != (c.get("cage_vertices"), c.get("cage_faces")):
        summary["note"] = (f"warm and cold runs gave different cages ({w.get('cage_vertices')}/{w.get('cage_faces')} "
                           f"vs {c.get('cage_vertices')}/{c.get('cage_faces')})")
    if "self_valid" in info and summary["valid"] is not None and info["self_valid"] != summary["valid"]:
        summary["note"] = (f"warpcage's own verification said {'valid' if info['self_valid'] else 'invalid'}, "
                           f"the audit {'valid' if summary['valid'] else 'invalid'}")
    if "stages" in info:
        summary["strategy"] = info.get("strategy")
        summary["self_valid"] = info.get("self_valid")
        summary["stages_warm"] = info.get("stages")
        summary["stages_cold"] = (c.get("method_info") or {}).get("stages")
    return summary


def write_json(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` through a temporary file, so a reader never sees half of it."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=1) + "\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------------
# results.md and chart.png


def _fmt(value, spec: str, missing: str = "–") -> str:
    return missing if value is None else format(value, spec)


def _ratio_table(records: list[dict]) -> dict[tuple[str, str], dict[str, float]]:
    """``{(case, method): {reference: warm / reference's warm}}`` within each case of this run."""
    warm = {(r["case"], r["method"]): r["warm_s"] for r in records if r.get("warm_s") is not None}
    ratios = {}
    for r in records:
        key = (r["case"], r["method"])
        ratios[key] = {}
        for ref in REFERENCE_METHODS:
            base = warm.get((r["case"], ref))
            if base and warm.get(key) is not None:
                ratios[key][ref] = warm[key] / base
    return ratios


def render_markdown(payload: dict) -> str:
    """``results.md``: machine, the main table, warpcage's stages, and the failures."""
    machine, records = payload["machine"], payload["records"]
    cases = {c["name"]: c for c in payload["cases"]}
    references = [m for m in REFERENCE_METHODS if any(r["method"] == m and r.get("warm_s") for r in records)]
    ratios = _ratio_table(records)
    gpus = ", ".join(g["name"] for g in machine.get("gpus") or []) or "none"
    loads = [x for r in records for side in ("warm", "cold") for x in (r.get(side) or {}).get("loadavg_1min", [])]
    load_line = []
    if loads:
        load_line = [f"- 1-minute load average around the runs: {min(loads):.2f} to {max(loads):.2f}"
                     + (f" (above the {machine['usable_cores']} cores at times: other processes shared the CPU, "
                        "compare the CPU-time column)" if max(loads) > machine["usable_cores"] + 0.5 else "")]
    note = [f"- note: {payload['settings']['note']}"] if payload["settings"].get("note") else []
    sources = sorted({r["source"] for r in records if r.get("source") and r["method"].startswith("warpcage")})
    if len(sources) > 1:
        note.append(f"- note: the package sources changed during the run ({len(sources)} versions: "
                    f"{', '.join(sources)}); the `source` field of each record in results.json says which ran")
    chosen = payload["settings"].get("sources", "live")
    if chosen not in ("live", "worktree"):
        measured = f"warpcage as committed in {chosen} = {str(machine.get('sources_commit'))[:10]}"
    else:
        measured = (f"warpcage from the working tree at commit {str(machine.get('git_commit'))[:10]}"
                    + (f" with local changes to {', '.join(machine['git_modified'])}"
                       if machine.get("git_modified") else "")
                    + (" (copied at the start)" if chosen == "worktree" else ""))
    if machine.get("source_fingerprint"):
        measured += f"; sources hash {machine['source_fingerprint']}"
    lines = [
        f"# Cage generation benchmark: {payload['tag']}",
        "",
        f"- date: {machine['date']}; {measured}",
        f"- CPU: {machine['cpu']}, {machine['usable_cores']} usable cores; RAM {machine['ram_gib']} GiB; GPU: {gpus}",
        f"- OS: {machine['os']}; Python {machine['python']}; Warp {machine.get('warp')}",
        "- packages: " + ", ".join(f"{k} {v}" for k, v in machine["packages"].items() if v),
        f"- settings: timeout {payload['settings']['timeout']:g} s per process, "
        f"warm time = fastest of {payload['settings']['repeats']} timed run(s) after one untimed run"
        + ("; warpcage cold runs with an empty kernel cache" if payload["settings"].get("fresh_kernel_cache") else ""),
        *load_line,
        *note,
        "",
        "Warm: in-process wall time of one call after one untimed call (CPU: the process's user + system time "
        "in that call, all threads). Cold: a fresh process, from its spawn to the end "
        "of one call (interpreter start, imports, loading the model, the call). Peak MB: the cold process's maximum "
        "resident set. Valid: `warpcage.audit.audit_cage`, the same for every method. Distances: from each model "
        "vertex to the cage surface, relative to the model's bounding-box diagonal. Vol.: cage volume / model volume. "
        "The last column(s): the method's warm time over warpcage's warm time on the same case, in this run.",
        "",
    ]
    header = ["case (paper model)", "model F", "target F", "method", "valid", "warm s", "CPU s", "cold s", "peak MB",
              "cage V/F", "max dist", "mean dist", "vol."] + [f"warm / {ref}" for ref in references]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in records:
        case = cases.get(r["case"], r.get("case_spec", {}))
        ok = r.get("status") == "ok"
        valid = ("yes" if r["valid"] else "**no**") if r.get("valid") is not None else "–"
        if not ok:
            valid = f"**{r.get('status')}**" + (f" ({valid})" if r.get("valid") is not None else "")
        cage = f"{r['cage_vertices']}/{r['cage_faces']}" if r.get("cage_faces") is not None else "–"
        row = [
            f"{r['case']} ({case.get('paper_model', '–')})",
            _fmt(r.get("model_faces"), "d"),
            str(case.get("faces", "–")),
            r["method"],
            valid,
            _fmt(r.get("warm_s"), ".2f"),
            _fmt(r.get("warm_cpu_s"), ".2f"),
            _fmt(r.get("cold_s"), ".2f"),
            _fmt(r.get("peak_mb"), ".0f")
            + ("" if r.get("gpu_mem_high_mb") is None else f" (+{r['gpu_mem_high_mb']:.0f} GPU)"),
            cage,
            _fmt(r.get("model_to_cage_max"), ".4f"),
            _fmt(r.get("model_to_cage_mean"), ".4f"),
            _fmt(r.get("volume_ratio"), ".3f"),
        ]
        row += [_fmt(ratios.get((r["case"], r["method"]), {}).get(ref), ".2f") for ref in references]
        lines.append("| " + " | ".join(row) + " |")

    stage_records = [r for r in records if r.get("stages_warm")]
    if stage_records:
        present = [s for s in STAGES if any(s in r["stages_warm"] for r in stage_records)]
        lines += ["", "## warpcage per stage (warm run, seconds)", "",
                  "| case | method | strategy | self-check | " + " | ".join(present) + " |",
                  "|" + "---|" * (4 + len(present))]
        for r in stage_records:
            cells = [_fmt(r["stages_warm"].get(s), ".3f") for s in present]
            self_check = "valid" if r.get("self_valid") else "invalid"
            lines.append(f"| {r['case']} | {r['method']} | {r.get('strategy')} | {self_check} | "
                         + " | ".join(cells) + " |")

    lines += _paper_table(payload)

    failures = [r for r in records if r.get("status") != "ok" or r.get("valid") is False or r.get("note")]
    if failures:
        lines += ["", "## Failures and notes", ""]
        for r in failures:
            audit = r.get("audit") or {}
            detail = r.get("error") or r.get("note") or ""
            if r.get("valid") is False:
                found = {k: audit.get(k) for k in ("watertight", "winding_consistent", "outward",
                                                   "cage_faces_intersecting", "model_faces_hit",
                                                   "model_vertices_outside") if k in audit}
                detail = (detail + "; " if detail else "") + "audit: " + ", ".join(f"{k}={v}" for k, v in found.items())
            if r.get("first_run_s") is not None and r.get("status") != "ok":
                detail += f" (its untimed first run took {r['first_run_s']:.1f} s)"
            lines.append(f"- {r['case']} / {r['method']}: {r.get('status')}: {detail}")
    return "\n".join(lines) + "\n"


def _paper_table(payload: dict) -> list[str]:
    """Table 1 of the paper beside this run's warpcage times: other models, other machine."""
    specs = [c for c in payload.get("cases", []) if c.get("paper_seconds") is not None]
    if not specs:
        return []
    warm = {(r["case"], r["method"]): r.get("warm_s") for r in payload["records"] if r.get("status") == "ok"}
    methods = sorted({m for _, m in warm if m.startswith("warpcage")})
    lines = ["", "## Beside the paper's Table 1", "",
             "Table 1 of Toth and Kunkli (2018): their models on an Intel i7 at 4.4 GHz. This run: the stand-in "
             "models above, on the machine above. Only the orders of magnitude compare.", "",
             "| case | paper model: faces -> cage faces | paper s | Nested Cages in the paper, s | "
             "stand-in: faces -> cage faces | "
             + " | ".join(f"{m} warm s" for m in methods) + " |",
             "|" + "---|" * (5 + len(methods))]
    for c in specs:
        nested = c.get("paper_nested_cages_seconds")
        model_faces = next((r.get("model_faces") for r in payload["records"] if r["case"] == c["name"]), None)
        cells = [_fmt(warm.get((c["name"], m)), ".2f") for m in methods]
        lines.append(f"| {c['name']} | {c.get('paper_model')}: "
                     f"{c.get('paper_input_faces')} -> {c.get('paper_cage_faces')} | "
                     f"{c['paper_seconds']:g} | {'failed' if nested is None else f'{nested:g}'} | "
                     f"{c.get('model')}: {model_faces} -> {c.get('faces')} | " + " | ".join(cells) + " |")
    return lines


def render_chart(payload: dict, path: Path) -> bool:
    """``chart.png``: warm time per case and method, log scale; hatched bars are invalid cages.

    Returns False when matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    import numpy as np

    records = payload["records"]
    cases = list(dict.fromkeys(r["case"] for r in records))
    methods = [m for m in METHODS if any(r["method"] == m for r in records)]
    lookup = {(r["case"], r["method"]): r for r in records}
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(cases))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(cases) + 2.0), 4.5))
    ok_times = [r["warm_s"] for r in records if r.get("warm_s")]
    floor = min(ok_times) / 3 if ok_times else 0.01
    for j, method in enumerate(methods):
        offsets = x - 0.4 + width * (j + 0.5)
        for i, case in enumerate(cases):
            r = lookup.get((case, method))
            if r is None:
                continue
            if r.get("warm_s"):
                ax.bar(offsets[i], r["warm_s"], width, color=f"C{j}", hatch=None if r.get("valid") else "//",
                       edgecolor="black", linewidth=0.5)
                ax.text(offsets[i], r["warm_s"] * 1.05, f"{r['warm_s']:.3g}", ha="center", va="bottom", fontsize=6)
            else:
                ax.text(offsets[i], floor * 1.1, r.get("status", "?"), rotation=90, ha="center", va="bottom",
                        fontsize=7, color=f"C{j}")
    handles = [plt.Rectangle((0, 0), 1, 1, color=f"C{j}") for j in range(len(methods))]
    ax.legend(handles, methods, fontsize=8, loc="upper left")
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor)
    ax.set_xticks(x)
    paper = {c["name"]: c.get("paper_model") for c in payload["cases"]}
    ax.set_xticklabels([f"{c}\n({paper.get(c)})" if paper.get(c) else c for c in cases], fontsize=8)
    ax.set_ylabel("warm time per cage (s, log scale)")
    ax.set_title(f"{payload['machine']['cpu']}, {payload['machine']['usable_cores']} cores"
                 + (f", {payload['machine']['gpus'][0]['name']}" if payload["machine"].get("gpus") else "")
                 + ("\n(hatched: cage failed the audit)" if any(r.get("valid") is False for r in records) else ""),
                 fontsize=9)
    ax.grid(axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_outputs(payload: dict, out: Path) -> None:
    """results.json, results.md and chart.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "results.json", payload)
    (out / "results.md").write_text(render_markdown(payload))
    if not render_chart(payload, out / "chart.png"):
        print("benchmark: matplotlib is not installed; no chart.png", file=sys.stderr)


# --------------------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=Path, default=DEFAULT_CASES, metavar="FILE",
                        help=f"case file (default {DEFAULT_CASES.relative_to(REPO_ROOT)})")
    parser.add_argument("--cases-only", metavar="NAME,...", help="run only these cases of the file")
    parser.add_argument("--methods", nargs="+", metavar="M",
                        help=f"methods to run, space- or comma-separated, of {', '.join(METHODS)} "
                             "(default: all that are installed)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="output folder (default docs/benchmarks/<machine tag>, e.g. docs/benchmarks/cpu)")
    parser.add_argument("--timeout", type=float, default=900.0, metavar="S",
                        help="seconds allowed to each worker process (default 900)")
    parser.add_argument("--repeats", type=int, default=3, metavar="N",
                        help="timed warm runs per pair, after the untimed one; the fastest is reported (default 3)")
    parser.add_argument("--sources", default="worktree", metavar="REV",
                        help="which warpcage to measure: 'worktree' (default: a copy of the working tree taken "
                             "at the start, used throughout), a git revision such as HEAD (its committed "
                             "files), or 'live' (whatever the working tree holds when each worker starts)")
    parser.add_argument("--fresh-kernel-cache", action="store_true",
                        help="give warpcage's cold runs an empty Warp kernel cache, so they include compiling")
    parser.add_argument("--render", type=Path, metavar="DIR",
                        help="only rebuild DIR/results.md and DIR/chart.png from DIR/results.json")
    # worker mode (used by the benchmark itself)
    parser.add_argument("--worker", choices=METHODS, help=argparse.SUPPRESS)
    parser.add_argument("--mode", choices=("warm", "cold"), default="warm", help=argparse.SUPPRESS)
    parser.add_argument("--case", help=argparse.SUPPRESS)
    parser.add_argument("--models", help=argparse.SUPPRESS)
    parser.add_argument("--spawned", type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("--evaluate", action="store_true", help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.worker:
        return worker_main(args)
    if args.repeats < 1:
        raise SystemExit("benchmark: --repeats must be at least 1")
    if args.render:
        payload = json.loads((args.render / "results.json").read_text())
        (args.render / "results.md").write_text(render_markdown(payload))
        render_chart(payload, args.render / "chart.png")
        return 0

    def log(message: str) -> None:
        print(f"{time.strftime('%H:%M:%S')} {message}", file=sys.stderr, flush=True)

    cases = load_cases(args.cases, args.cases_only)
    folder = models_folder()
    missing = [c["model"] for c in cases if not (folder / c["model"]).is_file()]
    if missing:
        raise SystemExit(f"benchmark: not in the models folder {folder}: {', '.join(missing)} "
                         "(set WARPCAGE_MODELS)")
    env = probe_environment()
    available = available_methods(env)
    if args.methods:
        methods = [m.strip() for item in args.methods for m in item.split(",") if m.strip()]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise SystemExit(f"benchmark: unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
    else:
        methods = [m for m in METHODS if available[m]]
    tag = machine_tag(env)
    out = args.out or REPO_ROOT / "docs" / "benchmarks" / tag
    with tempfile.TemporaryDirectory(prefix="warpcage-bench-src-") as frozen:
        args.frozen = None if args.sources == "live" else freeze_sources(Path(frozen), args.sources)
        payload = {
            "tag": tag,
            "machine": machine_info(env),
            "settings": {"timeout": args.timeout, "repeats": args.repeats,
                         "fresh_kernel_cache": args.fresh_kernel_cache, "sources": args.sources,
                         "cases_file": str(args.cases), "models": str(folder), "methods": methods,
                         "command": " ".join([Path(sys.executable).name, *sys.argv])},
            "cases": cases,
            "records": [],
        }
        payload["machine"]["source_fingerprint"] = source_fingerprint(args.frozen)
        if args.sources not in ("live", "worktree"):
            payload["machine"]["sources_commit"] = git_output("rev-parse", args.sources)
        run_all(payload, cases, methods, available, args, out, log)
    return 0


def run_all(payload: dict, cases: list[dict], methods: list[str], available: dict, args, out: Path, log) -> None:
    """Every (case, method) pair in turn, saving results.json after each; then the outputs."""
    out.mkdir(parents=True, exist_ok=True)
    log(f"{len(cases)} case(s) x {len(methods)} method(s) -> {out}")
    started = time.time()
    for case in cases:
        for method in methods:
            if not available[method]:
                record = {"case": case["name"], "method": method, "case_spec": case, "status": "unavailable",
                          "error": "not installed, or no CUDA device" if method == "warpcage-cuda" else "not installed"}
                log(f"[{case['name']}] {method}: unavailable")
            else:
                record = benchmark_pair(case, method, args, log)
            payload["records"].append(record)
            payload["settings"]["elapsed_s"] = round(time.time() - started, 1)
            write_json(out / "results.json", payload)
    if not args.frozen:
        end = source_fingerprint()
        if end != payload["machine"]["source_fingerprint"]:
            payload["settings"]["note"] = f"the package sources changed to {end} during the run"
    write_outputs(payload, out)
    log(f"done in {time.time() - started:.0f} s: {out / 'results.md'}")


if __name__ == "__main__":
    sys.exit(main())
