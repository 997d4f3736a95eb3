"""posefm.video_frames: a video's frames as `posefm run --video` decodes them."""

import shutil
import subprocess

import numpy as np
import pytest

import posefm
from conftest import INTRINSICS, NUM_T, SAMPLES, SEED, cli, read_samples_csv

pytestmark = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is missing (apt-get install ffmpeg)")


@pytest.fixture(scope="module")
def lossless(data):
    """The test frames as a lossless video (FFV1, RGB) at 10 frames per second."""
    video = data["dir"] / "frames.mkv"
    subprocess.run(
        ["ffmpeg", "-v", "error", "-y", "-framerate", "10", "-i", str(data["dir"] / "images" / "frame%d.png"),
         "-c:v", "ffv1", "-pix_fmt", "bgr0", str(video)],
        check=True,
    )
    return video


def test_video_frames_are_the_frames_with_their_times(data, lossless):
    frames = posefm.video_frames(lossless)
    assert len(frames) == len(data["frames"]) and frames.size == (160, 120) and frames.rotation == 0
    got = list(frames)
    assert [t for t, _ in got] == pytest.approx([0.0, 0.1, 0.2])
    for (_, img), want in zip(got, data["frames"]):
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8
        np.testing.assert_array_equal(img, want)


def test_an_odometry_fed_from_a_video_gives_the_cli_run(data, lossless):
    out = data["dir"] / "out-video"
    cli("run", "--weights", data["weights"], "--video", lossless, "--intrinsics", ",".join(map(str, INTRINSICS)),
        "--out", out, "--samples", SAMPLES, "--steps", NUM_T, "--seed", SEED)
    engine = posefm.Engine(data["weights"], samples=SAMPLES, num_t=NUM_T, seed=SEED)
    with engine.odometry(INTRINSICS) as stream:
        for stamp, frame in posefm.video_frames(lossless):
            stream.push(frame, stamp=stamp)
    np.testing.assert_array_equal(np.concatenate([m.samples for m in stream.motions]), read_samples_csv(out / "samples.csv"))
    np.testing.assert_allclose(stream.stamps, [0.0, 0.1, 0.2])


def test_a_file_that_is_no_video_is_refused_by_name(data):
    with pytest.raises(posefm.InputError, match="cannot read it as a video"):
        posefm.video_frames(data["dir"] / "calib.txt")
    with pytest.raises(posefm.InputError, match="nosuch.mp4"):
        posefm.video_frames(data["dir"] / "nosuch.mp4")
