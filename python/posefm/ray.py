"""Many sequences on a Ray cluster: ``python -m posefm.ray MANIFEST --out DIR``.

A manifest (JSON) lists the work::

    {
      "weights": "posefm.safetensors",
      "options": ["--samples", "10"],
      "sequences": [
        {"name": "kitti-00", "input": ["--dataset", "kitti", "kitti/sequences/00"], "chunk": 500},
        {"name": "phone", "input": ["--video", "clip.mp4", "--intrinsics", "1450,1450,960,540"]}
      ]
    }

Each sequence is any input ``posefm run`` takes (``input``: its flags), with the run's options
(the manifest's ``options``, then the sequence's own), whole or in chunks of ``chunk`` pairs that
overlap by one frame and are joined by ``posefm merge`` bit for bit. Paths are relative to the
manifest's folder, which every node must see at the same path (a shared file system).

The work runs on the cluster ``ray.init()`` finds (``--address``), on one worker actor per GPU
(``--workers``, ``--gpus-per-worker``). Each worker drives one ``posefm batch`` process, which
keeps its engine from one item to the next, so the weights load once per worker. A worker that
dies is restarted and its item run again (Ray's actor restarts and task retries). Each
sequence's folder, ``DIR/NAME``, holds the files ``posefm run`` writes and appears only when
complete (its chunks are run and merged under ``DIR/.posefm-ray`` and the folder renamed into
place), so a second run of the same manifest skips the finished sequences. ``DIR/summary.csv``
and ``DIR/summary.json`` give every sequence's status, ATE, RPE and uncertainty figures, or its
error.
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

try:
    import ray
except ImportError as e:  # pragma: no cover - the extra is not installed
    raise ImportError("posefm.ray needs Ray: pip install 'posefm[ray]' (or pip install ray)") from e

WORK = ".posefm-ray"


class ManifestError(ValueError):
    """A manifest that cannot be run, with the field it names."""


@dataclass
class Sequence:
    name: str
    input: List[str]
    options: List[str]
    chunk: Optional[int]


@dataclass
class Item:
    """One ``posefm run`` of a sequence, whole or one chunk of it."""

    sequence: str
    args: List[str]
    folder: Path
    frames: Optional[str] = None  # START:END of a chunk

    def label(self) -> str:
        return self.sequence + (f" frames {self.frames}" if self.frames else "")


@dataclass
class Outcome:
    name: str
    status: str  # done, failed, finished-before
    error: str = ""
    seconds: float = 0.0
    frames: int = 0
    pairs: int = 0
    chunks: int = 1
    metrics: Dict[str, Any] = field(default_factory=dict)


def load_manifest(path: Path) -> tuple[Path, List[Sequence]]:
    """The weights file and the sequences of a manifest, checked before any work starts."""
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ManifestError(f"{path}: {e}") from e

    def strings(value: Any, where: str) -> List[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ManifestError(f"{path}: {where} must be a list of strings (command-line flags)")
        # --flag=value as two words, so that the flags below are found in either form.
        split = [a.split("=", 1) if a.startswith("--") and "=" in a else [a] for a in value]
        return [w for words in split for w in words]

    if not isinstance(m, dict) or not isinstance(m.get("weights"), str):
        raise ManifestError(f'{path}: "weights" (the weights file) is missing')
    common = strings(m.get("options", []), '"options"')
    seqs = m.get("sequences")
    if not isinstance(seqs, list) or not seqs:
        raise ManifestError(f'{path}: "sequences" must list at least one sequence')
    out: List[Sequence] = []
    for i, s in enumerate(seqs):
        where = f"sequences[{i}]"
        if not isinstance(s, dict) or not isinstance(s.get("name"), str) or not s["name"]:
            raise ManifestError(f'{path}: {where} needs a "name"')
        name = s["name"]
        if "/" in name or name.startswith(".") or name in ("summary.csv", "summary.json"):
            raise ManifestError(f'{path}: {where} "name" {name!r} must be a plain folder name')
        if name in (o.name for o in out):
            raise ManifestError(f'{path}: {where}: two sequences are named {name!r}')
        options = common + strings(s.get("options", []), f'{where} "options"')
        chunk = s.get("chunk", m.get("chunk"))
        if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
            raise ManifestError(f'{path}: {where} "chunk" must be a number of pairs, at least 1')
        for flag in ("-w", "--weights", "-o", "--out"):
            if flag in options:
                raise ManifestError(f'{path}: {where}: {flag} is the manifest\'s to give')
        if chunk is not None and "--frames" in options:
            raise ManifestError(f'{path}: {where}: "chunk" sets --frames itself')
        # What `posefm merge` does not join (it refuses --skip-bad-frames and --scale FILE
        # runs itself, naming the chunk).
        for flag in ("--odometry-out", "--save-flow"):
            if chunk is not None and flag in options:
                raise ManifestError(f'{path}: {where}: {flag} is for whole sequences, not chunks')
        if "--stride" in options:
            k = options.index("--stride") + 1
            if k == len(options) or not options[k].isdigit() or int(options[k]) < 1:
                raise ManifestError(f"{path}: {where}: --stride takes a whole number, at least 1")
        out.append(Sequence(name, strings(s.get("input"), f'{where} "input"'), options, chunk))
    return Path(m["weights"]), out


def _die_with_parent() -> None:
    """In the ``posefm batch`` child: killed when the worker dies (Linux), so that a retried
    item never runs beside the one it replaces."""
    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@ray.remote(max_restarts=3, max_task_retries=3)
class Worker:
    """One ``posefm batch`` process, fed one request at a time."""

    def __init__(self, posefm: str, cwd: str) -> None:
        self.command, self.cwd = [posefm, "batch"], cwd
        self.batch = self._start()
        self.asked = 0

    def _start(self) -> subprocess.Popen:
        return subprocess.Popen(
            self.command,
            cwd=self.cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )

    def pid(self) -> int:
        return os.getpid()

    def ask(self, request: Dict[str, Any]) -> Dict[str, Any]:
        """The answer of ``posefm batch`` to `request`; a batch process that died (a crash, the
        OOM killer) is started again for the next request. The request's ``out`` folder is
        emptied first: a retry must not inherit what a killed attempt half wrote there."""
        if self.batch.poll() is not None:
            self.batch = self._start()
        self.asked += 1
        request = dict(request, id=self.asked)
        out = request.pop("out", None)
        if out:
            shutil.rmtree(out, ignore_errors=True)
        assert self.batch.stdin and self.batch.stdout
        try:
            self.batch.stdin.write(json.dumps(request) + "\n")
            self.batch.stdin.flush()
            # The answer is the line with this request's id; anything else a library printed
            # to stdout is passed on to the worker's log.
            for line in self.batch.stdout:
                try:
                    reply = json.loads(line)
                except ValueError:
                    reply = None
                if isinstance(reply, dict) and reply.get("id") == self.asked:
                    reply["pid"] = os.getpid()
                    return reply
                print(f"posefm batch: {line.rstrip()}", file=sys.stderr)
        except BrokenPipeError:
            pass
        code = self.batch.wait()
        return {"ok": False, "error": f"posefm batch ended (exit {code})", "pid": os.getpid()}


def _say(line: str) -> None:
    print(f"posefm.ray: {line}", flush=True)


def _chunks(seq: Sequence, frames: int) -> List[str]:
    """--frames ranges of `seq.chunk` pairs each, every chunk starting at the last frame of the
    one before. They count source frames: with --stride S a pair spans S of them, and the
    last frame the run keeps is the last multiple of S."""
    stride = int(seq.options[seq.options.index("--stride") + 1]) if "--stride" in seq.options else 1
    span = seq.chunk * stride  # type: ignore[operator]
    last = (frames - 1) // stride * stride
    return [f"{a}:{min(a + span, last) + 1}" for a in range(0, max(last, 1), span)]


class Job:
    def __init__(self, manifest: Path, out: Path, posefm: str, workers: int, gpus: float):
        self.base = manifest.resolve().parent
        weights, self.sequences = load_manifest(manifest)
        self.weights = str(weights)
        self.out = out.resolve()
        self.work = self.out / WORK
        self.actors = [
            Worker.options(num_gpus=gpus).remote(posefm, str(self.base)) for _ in range(workers)
        ]
        pids = ray.get([a.pid.remote() for a in self.actors])
        _say(f"{workers} worker(s) ready, pids {' '.join(map(str, pids))}")

    def _ask_all(self, requests: List[Dict[str, Any]], what: List[str]) -> List[Dict[str, Any]]:
        """The replies of `requests`, in their order, each on the next idle worker; a line per
        reply. A worker that dies is restarted and the request sent again (Ray's retries);
        past those, the request fails with the reason."""
        replies: List[Dict[str, Any]] = [{} for _ in requests]
        idle = list(self.actors)
        running: Dict[Any, tuple[int, Any]] = {}
        todo = list(range(len(requests)))
        while todo or running:
            while todo and idle:
                i, actor = todo.pop(0), idle.pop()
                running[actor.ask.remote(requests[i])] = (i, actor)
            [ready], _ = ray.wait(list(running), num_returns=1)
            i, actor = running.pop(ready)
            try:
                reply = ray.get(ready)
                idle.append(actor)
            except ray.exceptions.RayActorError as e:  # its restarts are spent: not used again
                reply = {"ok": False, "error": f"the worker died and its retries are spent: {e}"}
                self.actors.remove(actor)
            except ray.exceptions.RayError as e:
                reply = {"ok": False, "error": f"Ray: {e}"}
                idle.append(actor)
            if not self.actors:
                for k in todo:
                    replies[k] = {"ok": False, "error": "every worker died"}
                todo = []
            replies[i] = reply
            reply.setdefault("error", "no error given")
            status = f"{reply['seconds']:.1f} s" if "seconds" in reply else "done"
            if reply.get("engine_reused"):
                status += ", engine kept"
            if not reply["ok"]:
                status = f"failed: {reply['error']}"
            n = len(requests) - len(todo) - len(running)
            _say(f"[{n}/{len(requests)}] {what[i]}: {status} (worker pid {reply.get('pid', '?')})")
        return replies

    def run(self) -> List[Outcome]:
        outcomes: Dict[str, Outcome] = {}
        todo: List[Sequence] = []
        for seq in self.sequences:
            if (self.out / seq.name).is_dir():
                outcomes[seq.name] = Outcome(seq.name, "finished-before")
                _say(f"{seq.name}: finished before ({self.out / seq.name}), skipped")
            else:
                todo.append(seq)
        # How many frames each chunked sequence has, for its chunks' ranges.
        chunked = [s for s in todo if s.chunk]
        counts = self._ask_all(
            [{"args": self._run_args(s, self.work / s.name / "count"), "count": True} for s in chunked],
            [f"{s.name}: counting frames" for s in chunked],
        )
        items: List[Item] = []
        for seq in todo:
            if seq.chunk:
                reply = counts[chunked.index(seq)]
                if not reply["ok"]:
                    outcomes[seq.name] = Outcome(seq.name, "failed", reply["error"])
                    continue
                for k, frames in enumerate(_chunks(seq, reply["frames"])):
                    folder = self.work / seq.name / f"chunk-{k:04}"
                    args = self._run_args(seq, folder) + ["--frames", frames]
                    items.append(Item(seq.name, args, folder, frames))
            else:
                folder = self.work / seq.name / "whole"
                items.append(Item(seq.name, self._run_args(seq, folder), folder))
        replies = self._ask_all(
            [{"args": i.args, "out": str(i.folder)} for i in items], [i.label() for i in items]
        )
        # Sequences whose runs all finished: chunks merged, then the folder moved into place.
        merges: List[Sequence] = []
        for seq in todo:
            if seq.name in outcomes:
                continue
            mine = [(i, r) for i, r in zip(items, replies) if i.sequence == seq.name]
            failed = [
                (f"frames {i.frames}: " if i.frames else "") + r["error"] for i, r in mine if not r["ok"]
            ]
            if failed:
                outcomes[seq.name] = Outcome(seq.name, "failed", "; ".join(failed))
                continue
            outcomes[seq.name] = Outcome(
                seq.name,
                "done",
                seconds=sum(r["seconds"] for _, r in mine),
                chunks=len(mine),
            )
            if seq.chunk:
                merges.append(seq)
        merged = self._ask_all(
            [
                {"args": ["merge", str(self.work / s.name / "merged")]
                 + [str(i.folder) for i in items if i.sequence == s.name],
                 "out": str(self.work / s.name / "merged")}
                for s in merges
            ],
            [f"{s.name}: merging {outcomes[s.name].chunks} chunks" for s in merges],
        )
        for seq, reply in zip(merges, merged):
            if not reply["ok"]:
                outcomes[seq.name] = Outcome(seq.name, "failed", f"merge: {reply['error']}")
        for seq in todo:
            o = outcomes[seq.name]
            if o.status != "done":
                continue
            done = self.work / seq.name / ("merged" if seq.chunk else "whole")
            try:
                os.rename(done, self.out / seq.name)  # refused where a folder is in the way
            except OSError as e:
                outcomes[seq.name] = Outcome(seq.name, "failed", f"{self.out / seq.name}: {e}")
                continue
            shutil.rmtree(self.work / seq.name, ignore_errors=True)
        for o in outcomes.values():
            self._read_metrics(o)
        return [outcomes[s.name] for s in self.sequences]

    def _run_args(self, seq: Sequence, folder: Path) -> List[str]:
        return ["run", "-q", "-w", self.weights, "-o", str(folder)] + seq.input + seq.options

    def _read_metrics(self, o: Outcome) -> None:
        folder = self.out / o.name
        if o.status == "failed":
            return
        try:
            o.frames = len((folder / "frames.csv").read_text().splitlines()) - 1
            o.pairs = len((folder / "motions.csv").read_text().splitlines()) - 1
            metrics = folder / "metrics.json"
            if metrics.is_file():
                o.metrics = json.loads(metrics.read_text())
        except (OSError, ValueError) as e:
            o.error = f"{folder}: {e}"


SUMMARY_COLUMNS = [
    "name", "status", "frames", "pairs", "chunks", "seconds", "ate_rmse", "rpe_trans_rmse",
    "rpe_rot_rmse_deg", "nees_pose_median", "coverage_pose_2sigma", "error",
]


def _row(o: Outcome) -> Dict[str, Any]:
    m = o.metrics
    u = m.get("uncertainty") or {}

    def get(*keys: Any) -> Any:
        v: Any = m if keys[0] != "u" else u
        for k in keys[1:] if keys[0] == "u" else keys:
            try:
                v = v[k]
            except (KeyError, IndexError, TypeError):
                return ""
        return v

    return {
        "name": o.name,
        "status": o.status,
        "frames": o.frames,
        "pairs": o.pairs,
        "chunks": o.chunks,
        "seconds": round(o.seconds, 3),
        "ate_rmse": get("ate", "rmse"),
        "rpe_trans_rmse": get("rpe", "trans_rmse"),
        "rpe_rot_rmse_deg": get("rpe", "rot_rmse_deg"),
        "nees_pose_median": get("u", "nees", "pose", "median"),
        "coverage_pose_2sigma": get("u", "coverage", "pose", 1),
        "error": o.error,
    }


def write_summary(out: Path, outcomes: List[Outcome]) -> None:
    """summary.csv (one row per sequence) and summary.json (the rows, each with its whole
    metrics.json), written atomically."""
    rows = [_row(o) for o in outcomes]
    tmp = out / ".summary.csv.tmp"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, SUMMARY_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out / "summary.csv")
    tmp = out / ".summary.json.tmp"
    full = [dict(r, metrics=o.metrics) for r, o in zip(rows, outcomes)]
    tmp.write_text(json.dumps({"sequences": full}, indent=1) + "\n")
    os.replace(tmp, out / "summary.json")


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m posefm.ray",
        description="Run the sequences of a manifest on a Ray cluster (see posefm.ray's docstring).",
    )
    p.add_argument("manifest", type=Path, help="the manifest (JSON)")
    p.add_argument("--out", type=Path, required=True, help="one folder per sequence goes here")
    p.add_argument("--address", help="the cluster (default: what ray.init() finds)")
    p.add_argument("--workers", type=int, help="worker actors (default: the cluster's GPUs, else 1)")
    p.add_argument("--gpus-per-worker", type=float, help="default: 1 where the cluster has GPUs, else 0")
    p.add_argument(
        "--posefm",
        default=os.environ.get("POSEFM_BIN", "posefm"),
        help="the posefm program on the nodes (default: POSEFM_BIN, else posefm on PATH)",
    )
    args = p.parse_args(argv)
    try:
        load_manifest(args.manifest)
    except ManifestError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    (args.out / WORK).mkdir(parents=True, exist_ok=True)
    # One job at a time on an --out: a second would share its chunks' folders.
    lock = (args.out / WORK / "lock").open("w")  # held until the process ends
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        print(f"error: {args.out}: another posefm.ray job is writing there", file=sys.stderr)
        return 1
    start = time.monotonic()
    ray.init(address=args.address, log_to_driver=False)
    gpus_in_cluster = int(ray.cluster_resources().get("GPU", 0))
    gpus = args.gpus_per_worker if args.gpus_per_worker is not None else (1 if gpus_in_cluster else 0)
    workers = args.workers or max(gpus_in_cluster, 1)
    # The workers start it in the manifest's folder: a relative path is the caller's.
    posefm = str(Path(args.posefm).resolve()) if os.sep in args.posefm else args.posefm
    job = Job(args.manifest, args.out, posefm, workers, gpus)
    outcomes = job.run()
    write_summary(args.out.resolve(), outcomes)
    failed = [o for o in outcomes if o.status == "failed"]
    frames = sum(o.frames for o in outcomes if o.status == "done")
    took = time.monotonic() - start
    _say(
        f"{len(outcomes) - len(failed)} of {len(outcomes)} sequences done, {frames} frames in "
        f"{took:.1f} s ({frames / max(took, 1e-9):.2f} frames/s, Ray's start included); "
        f"wrote {args.out / 'summary.csv'}"
    )
    for o in failed:
        print(f"error: {o.name}: {o.error}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    # Through the installed module, so that Ray sends the workers a reference to posefm.ray's
    # Worker rather than this script's copy of it.
    from posefm.ray import main as _main

    sys.exit(_main())
