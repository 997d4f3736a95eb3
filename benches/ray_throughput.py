"""posefm.ray's throughput on the local cluster of tests/ray/cluster.py (a head and two worker
nodes of one CPU each on 127.0.0.1), with 1 and 2 workers: frames per second over the whole
job, ray.init and the workers' start included (the cluster's own start is printed apart).
Run it inside a network namespace, as the test:

    unshare --net bash tests/ros2/in-netns VENV/bin/python benches/ray_throughput.py POSEFM WORK

Four sequences of 5 frames each (the test frames, 640x480), whole, 2 samples and 2 steps.
"""

import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ray"))
import cluster  # noqa: E402


def main() -> int:
    posefm, work = sys.argv[1], Path(sys.argv[2])
    work.mkdir(parents=True, exist_ok=True)
    cluster.sh(posefm, "-q", "synth-weights", "-o", str(work / "w.safetensors"))
    names = [f"seq-{k}" for k in range(4)]
    for name in names:
        cluster.frames(work / "frames" / name, 5)
    manifest = work / "manifest.json"
    manifest.write_text(json.dumps({
        "weights": "w.safetensors",
        "options": ["--intrinsics", "320,320,320,240", "--samples", "2", "--steps", "2"],
        "sequences": [{"name": n, "input": ["--images", f"frames/{n}"]} for n in names],
    }))
    nodes: list = []
    figures = {}
    try:
        figures["cluster_start_s"] = round(cluster.start_cluster(sys.executable, work, nodes), 1)
        for workers in (1, 2):
            code, lines, _ = cluster.job(sys.executable, posefm, manifest,
                                         work / f"out-{workers}", kill=False, workers=workers)
            assert code == 0, lines
            took = re.search(r"(\d+) frames in ([\d.]+) s", lines[-1])
            assert took, lines[-1]
            frames, seconds = int(took[1]), float(took[2])
            figures[f"{workers}_workers"] = {"frames": frames, "seconds": seconds,
                                             "fps": round(frames / seconds, 3)}
    finally:
        cluster.stop_cluster(nodes)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
