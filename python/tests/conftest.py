"""Inputs shared by the tests: synthetic weights, a few small frames, and what the posefm
command line makes of them (the references the package must reproduce)."""

import json
import os
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

import posefm

REPO = Path(__file__).resolve().parents[2]
#: The CLI the package is compared with: POSEFM_BIN, else the repository's release build.
POSEFM_BIN = Path(os.environ.get("POSEFM_BIN", REPO / "target" / "release" / "posefm"))

# The CLI run and the engines of the tests use these.
SAMPLES, NUM_T, SEED = 4, 3, 11
INTRINSICS = (200.0, 210.0, 80.0, 60.0)
FRAMES = 3


def cli(*args, check=True):
    """Runs the posefm CLI; returns (returncode, stdout, stderr)."""
    if not POSEFM_BIN.is_file():
        pytest.fail(f"{POSEFM_BIN} is missing: build it with `cargo build --release` (or set POSEFM_BIN)")
    p = subprocess.run([str(POSEFM_BIN), *map(str, args)], capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"posefm {' '.join(map(str, args))} failed: {p.stderr}")
    return p.returncode, p.stdout, p.stderr


def cli_error(*args):
    """The message of a failing CLI command (its `error: ...` line without the prefix)."""
    code, _, err = cli(*args, check=False)
    assert code == 1, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("error: "), err
    return line[len("error: "):]


def write_png(path, img):
    """An 8-bit PNG (RGB or grey) without any imaging library."""
    h, w = img.shape[:2]
    color = 2 if img.ndim == 3 else 0
    raw = b"".join(b"\x00" + np.ascontiguousarray(img[y]).tobytes() for y in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    header = struct.pack(">IIBBBBB", w, h, 8, color, 0, 0, 0)
    Path(path).write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    )


def frame(i, w=160, h=120):
    """Frame i of a smoothly moving pattern (the one of tests/common write_frames)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = x + 2.5 * i, y + 0.8 * i

    def v(a, b, c):
        return (128 + 60 * np.sin(a * x + b * y) + 40 * np.cos(c * y - 0.05 * x)).astype(np.uint8)

    return np.stack([v(0.3, 0.1, 0.25), v(0.17, -0.2, 0.1), v(0.05, 0.33, 0.4)], axis=-1)


def ground_truth(n):
    """n camera poses turning about y and moving forward, as 4x4 arrays."""
    poses = []
    for i in range(n):
        a = 0.05 * i
        p = np.eye(4)
        p[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        p[:3, 3] = [0.1 * i, 0.02 * i * i, 1.0 * i]
        poses.append(p)
    return np.array(poses)


def read_csv(path):
    lines = Path(path).read_text().splitlines()
    return lines[0].split(","), [[float(v) for v in line.split(",")] for line in lines[1:]]


def read_samples_csv(path):
    """samples.csv's tx..rz as (rows, 6) float64 of the f32 values the CLI wrote (in f32's
    shortest digits, so they are parsed as f32)."""
    lines = Path(path).read_text().splitlines()[1:]
    return np.array([line.split(",")[2:8] for line in lines], dtype=np.float32).astype(np.float64)


def read_flo(path):
    """A Middlebury .flo file as (h, w, 2) float32."""
    data = Path(path).read_bytes()
    magic, w, h = struct.unpack("<fii", data[:12])
    assert magic == 202021.25
    return np.frombuffer(data[12:], dtype="<f4").reshape(h, w, 2)


@pytest.fixture(scope="session")
def data(tmp_path_factory):
    """Weights, frames, calibration and ground truth, and the CLI's outputs on them."""
    d = tmp_path_factory.mktemp("posefm")
    weights = d / "w.safetensors"
    cli("synth-weights", "--seed", 7, "--out", weights)
    images = d / "images"
    images.mkdir()
    frames = [frame(i) for i in range(FRAMES)]
    paths = []
    for i, img in enumerate(frames):
        paths.append(images / f"frame{i}.png")
        write_png(paths[-1], img)
    grey = (frames[0].astype(np.uint16).sum(axis=2) // 3).astype(np.uint8)
    write_png(d / "grey.png", grey)
    calib = d / "calib.txt"
    calib.write_text("# fx fy cx cy\n" + " ".join(map(str, INTRINSICS)) + "\n")
    gt = ground_truth(FRAMES)
    (d / "gt.kitti").write_text("".join(" ".join(repr(float(v)) for v in p[:3].ravel()) + "\n" for p in gt))
    # The same poses as TUM (rotations about y: q = (0, sin(a/2), 0, cos(a/2))).
    (d / "gt.tum").write_text(
        "".join(
            f"{i} " + " ".join(repr(float(v)) for v in [*p[:3, 3], 0, np.sin(0.025 * i), 0, np.cos(0.025 * i)]) + "\n"
            for i, p in enumerate(gt)
        )
    )
    out = d / "out"
    cli("run", "--weights", weights, "--images", images, "--calib", calib, "--out", out,
        "--samples", SAMPLES, "--steps", NUM_T, "--seed", SEED)
    cli("flow", "--weights", weights, "--img1", paths[0], "--img2", paths[1], "--out", d / "flow.flo")
    samples = read_samples_csv(out / "samples.csv")
    pairs = FRAMES - 1
    return {
        "dir": d,
        "weights": weights,
        "paths": paths,
        "frames": frames,
        "grey": grey,
        "calib": calib,
        "gt": gt,
        "out": out,
        "flow": read_flo(d / "flow.flo"),
        # (pairs, m, 6) from samples.csv: pair,sample,tx..rz,frame0,frame1
        "samples": samples.reshape(pairs, -1, 6),
        "motions": np.array(read_csv(out / "motions.csv")[1]),
        "covariances": np.array(read_csv(out / "covariances.csv")[1]),
        "trajectory": np.loadtxt(out / "trajectory.kitti", ndmin=2),
    }


@pytest.fixture(scope="session")
def engine(data):
    """The engine of the odometry test (the only one drawing its x0 stream: never call
    estimate on it), the flow tests and the errors."""
    return posefm.Engine(data["weights"], samples=SAMPLES, num_t=NUM_T, seed=SEED)


def cli_eval_json(*args):
    _, out, _ = cli("eval", *args, "--json")
    json.loads(out)
    return out.strip()
