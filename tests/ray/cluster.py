"""posefm.ray on a real Ray cluster: a head and two worker nodes started with `ray start` on
127.0.0.1. Run it inside a network namespace of its own (.ci/run: `unshare --net bash
tests/ros2/in-netns python tests/ray/cluster.py POSEFM WORK`), so Ray listens on nothing
outside it; usage statistics off.

Four sequences: two of 3 frames run whole, one of 7 frames in three chunks, and one whose
folder is missing. One worker is killed by its PID while it runs an item. Checks: the job ends
with exit 1 and the missing folder's error in summary.csv, and the other three sequences'
folders equal `posefm run` on each whole sequence, file for file and byte for byte; a reply
came from the restarted worker; a second run of the manifest skips the finished sequences.
Prints the figures as one JSON line; exits non-zero on any difference.
"""

import csv
import json
import os
import queue
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

PORT = 6390
DEADLINE_S = 900
REPO = Path(__file__).resolve().parents[2]


def sh(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, check=True, text=True, capture_output=True, **kw)


def frames(folder: Path, n: int) -> None:
    folder.mkdir(parents=True)
    for i in range(n):
        shutil.copy(REPO / f"tests/data/frame{i % 2}.png", folder / f"{i:06}.png")


def node(ray: str, log: Path, *args: str) -> subprocess.Popen:
    """A Ray node in the foreground (`--block`): its processes end with it, by our PID."""
    common = ["--node-ip-address=127.0.0.1", "--object-store-memory=100000000", "--block"]
    return subprocess.Popen([ray, "start", *args, *common], stdout=log.open("w"),
                            stderr=subprocess.STDOUT)


def wait_for_nodes(python: str, count: int, work: Path, starting=None) -> bool:
    """Whether `count` nodes are alive within 120 s; False at once when `starting` (the node
    being started) ended first."""
    probe = (
        "import ray; ray.init(address='127.0.0.1:%d', log_to_driver=False); "
        "print(sum(n['Alive'] for n in ray.nodes()))" % PORT
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        r = subprocess.run([python, "-c", probe], text=True, capture_output=True)
        if r.returncode == 0 and r.stdout.strip().splitlines()[-1:] == [str(count)]:
            return True
        if starting is not None and starting.poll() is not None:
            return False
        time.sleep(2)
    if starting is not None:
        return False
    logs = "".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(work.glob("*.log")))
    raise SystemExit(f"the cluster did not reach {count} nodes:\n{logs}")


def start_cluster(python: str, work: Path, nodes: list) -> float:
    """A head (no CPUs: it runs no worker) and two worker nodes of one CPU each, appended to
    `nodes` as they start; the seconds until all three are up."""
    # Ray's token authentication (on by default): a token of this cluster's own, for its nodes
    # and the driver, inherited from here.
    token = work / "ray-token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    os.environ.update(RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN_PATH=str(token))
    ray = str(Path(python).parent / "ray")
    started = time.monotonic()
    nodes.append(node(ray, work / "head.log", "--head", f"--port={PORT}", "--num-cpus=0",
                      "--num-gpus=0", "--include-dashboard=false", "--disable-usage-stats"))
    wait_for_nodes(python, 1, work)
    # One worker node at a time: two starting together on one address can time out (seen
    # once in CI). A node whose `ray start` ended before it joined is started once more.
    for k in range(2):
        for attempt in range(2):
            log = work / f"worker{k}-{attempt}.log"
            nodes.append(node(ray, log, f"--address=127.0.0.1:{PORT}", "--num-cpus=1",
                              "--num-gpus=0"))
            if wait_for_nodes(python, k + 2, work, nodes[-1]):
                break
        else:
            raise SystemExit(f"worker node {k} did not join the cluster:\n{log.read_text()[-3000:]}")
    return time.monotonic() - started


def stop_cluster(nodes: list) -> None:
    """Ends the nodes this process started (their `ray start --block`), by PID."""
    for p in reversed(nodes):
        p.send_signal(signal.SIGTERM)
    for p in reversed(nodes):
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()


def job(python: str, posefm: str, manifest: Path, out: Path, kill: bool, workers: int = 2) -> tuple:
    """Runs the manifest; with `kill`, kills a busy worker after the first item's reply. Returns
    (exit code, output lines, pid killed)."""
    cmd = [python, "-m", "posefm.ray", str(manifest), "--out", str(out),
           "--address", f"127.0.0.1:{PORT}", "--workers", str(workers), "--gpus-per-worker", "0",
           "--posefm", posefm]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    # Lines through a queue, so that a job that hangs without a word still meets the deadline.
    lines_in: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines_in.put(l) for l in p.stdout] + [lines_in.put(None)],
                     daemon=True).start()
    lines, pids, killed = [], [], None
    deadline = time.monotonic() + DEADLINE_S
    while True:
        try:
            line = lines_in.get(timeout=max(deadline - time.monotonic(), 0))
        except queue.Empty:
            p.kill()
            raise SystemExit("the job ran past its deadline")
        if line is None:
            break
        line = line.rstrip()
        print(line, flush=True)
        lines.append(line)
        if "worker(s) ready, pids" in line:
            pids = [int(x) for x in line.split("pids ")[1].split()]
        # The first run's reply: the other worker is in the middle of an item.
        if kill and killed is None and "] seq-" in line and "counting" not in line:
            replied = int(line.rsplit("worker pid ", 1)[1].rstrip(")").split(",")[0])
            killed = next(pid for pid in pids if pid != replied)
            os.kill(killed, signal.SIGKILL)
            print(f"cluster.py: killed worker pid {killed}", flush=True)
    return p.wait(), lines, killed


def same_folders(a: Path, b: Path) -> list:
    names = sorted(f.name for f in a.iterdir())
    assert names == sorted(f.name for f in b.iterdir()), (a, names, sorted(os.listdir(b)))
    differ = [n for n in names if (a / n).read_bytes() != (b / n).read_bytes()]
    assert not differ, f"{b} differs from {a} in {differ}"
    return names


def main() -> int:
    posefm, work = sys.argv[1], Path(sys.argv[2])
    python = sys.executable
    work.mkdir(parents=True, exist_ok=True)
    weights = work / "w.safetensors"
    sh(posefm, "-q", "synth-weights", "-o", str(weights))
    lengths = {"seq-a": 3, "seq-b": 7, "seq-c": 3}
    for name, n in lengths.items():
        frames(work / "frames" / name, n)
    run_opts = ["--intrinsics", "320,320,320,240", "--samples", "2", "--steps", "2"]
    manifest = work / "manifest.json"
    seqs = [{"name": n, "input": ["--images", f"frames/{n}"]} for n in lengths]
    seqs[1]["chunk"] = 2
    seqs.append({"name": "seq-missing", "input": ["--images", "frames/nosuch"]})
    manifest.write_text(json.dumps({"weights": "w.safetensors", "options": run_opts, "sequences": seqs}))

    # The reference: `posefm run` on each whole sequence, given as the manifest gives it (paths
    # relative to its folder: frames.csv and run.json name them).
    for name in lengths:
        sh(posefm, "-q", "run", "-w", "w.safetensors", "-i", f"frames/{name}",
           "-o", f"ref/{name}", *run_opts, cwd=work)

    nodes: list = []
    try:
        cluster_s = start_cluster(python, work, nodes)
        out = work / "out"
        # What an earlier job killed mid-write leaves in the work folders (a stray temporary
        # file, a torn output): every attempt must start from an empty folder.
        for stale in ["seq-a/whole/.covariances.csv.1-1.tmp", "seq-a/whole/motions.csv",
                      "seq-b/chunk-0001/.samples.csv.1-2.tmp", "seq-b/merged/run.json"]:
            (out / ".posefm-ray" / stale).parent.mkdir(parents=True, exist_ok=True)
            (out / ".posefm-ray" / stale).write_text("torn")
        code, lines, killed = job(python, posefm, manifest, out, kill=True)
        assert code == 1, f"exit {code}: the missing folder must fail the job"
        assert killed is not None, "no worker was killed"
        ready = next(l for l in lines if "ready, pids" in l)
        first = {int(x) for x in ready.split("pids ")[1].split()}
        replied = {int(l.rsplit("worker pid ", 1)[1].rstrip(")").split(",")[0])
                   for l in lines if "worker pid " in l and "pid ?" not in l}
        assert replied - first, f"no reply from a restarted worker: {replied} vs {first}"
        assert any("engine kept" in l for l in lines), "no worker kept its engine"
        rows = {r["name"]: r for r in csv.DictReader((out / "summary.csv").open())}
        assert rows["seq-missing"]["status"] == "failed", rows["seq-missing"]
        assert "no such folder" in rows["seq-missing"]["error"], rows["seq-missing"]
        compared = {}
        for name, n in lengths.items():
            assert rows[name]["status"] == "done", rows[name]
            assert int(rows[name]["frames"]) == n, rows[name]
            compared[name] = len(same_folders(work / "ref" / name, out / name))
        assert rows["seq-b"]["chunks"] == "3", rows["seq-b"]
        assert not (out / ".posefm-ray" / "seq-b").exists(), "the chunks were left behind"
        assert json.loads((out / "summary.json").read_text())["sequences"][1]["name"] == "seq-b"

        # Again: the finished sequences are skipped, the missing one fails again.
        before = {n: (out / n / "motions.csv").stat().st_mtime_ns for n in lengths}
        code2, lines2, _ = job(python, posefm, manifest, out, kill=False)
        assert code2 == 1, code2
        skipped = [l for l in lines2 if "finished before" in l]
        assert len(skipped) == 3, lines2
        assert before == {n: (out / n / "motions.csv").stat().st_mtime_ns for n in lengths}
        rows2 = {r["name"]: r["status"] for r in csv.DictReader((out / "summary.csv").open())}
        assert rows2 == {"seq-a": "finished-before", "seq-b": "finished-before",
                         "seq-c": "finished-before", "seq-missing": "failed"}, rows2
        print(json.dumps({"cluster_start_s": round(cluster_s, 1), "killed_pid": killed,
                          "files_compared": compared, "job": lines[-1]}))
    finally:
        stop_cluster(nodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
