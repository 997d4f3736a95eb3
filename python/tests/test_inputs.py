"""Accepted images, intrinsics and trajectories in every dtype and layout, and the errors of
everything else: clear messages, the CLI's where the CLI reads the same input."""

import numpy as np
import pytest

import posefm
from posefm._posefm import _frame_rgba
from conftest import INTRINSICS, NUM_T, SAMPLES, cli, cli_error


def rgba(img):
    h, w = img.shape[:2]
    grey = img if img.ndim == 2 else None
    out = np.empty((h, w, 4), np.uint8)
    out[..., :3] = img[..., None] if grey is not None else img
    out[..., 3] = 255
    return out.tobytes()


def test_image_arrays_of_every_layout_upload_the_pixels_of_their_file(data):
    img, path = data["frames"][0], data["paths"][0]
    h, w = img.shape[:2]
    from_file = _frame_rgba(path)
    assert from_file == (w, h, rgba(img))
    big = np.zeros((2 * h, 2 * w, 3), np.uint8)
    big[1::2, ::2] = img
    layouts = {
        "C": img,
        "F": np.asfortranarray(img),
        "strided": big[1::2, ::2],
        "flipped twice": img[::-1][::-1],
        "read-only": np.frombuffer(img.tobytes(), np.uint8).reshape(img.shape),
    }
    for name, arr in layouts.items():
        assert _frame_rgba(arr) == from_file, name
    # BGR arrays (OpenCV's order) with bgr=True, as copies or as reversed views.
    bgr = img[..., ::-1]
    assert _frame_rgba(bgr, bgr=True) == from_file
    assert _frame_rgba(np.ascontiguousarray(bgr), bgr=True) == from_file
    assert _frame_rgba(img, bgr=True) != from_file
    # Paths as str or os.PathLike.
    assert _frame_rgba(str(path)) == from_file


def test_grey_arrays_upload_the_pixels_of_a_grey_file(data):
    grey = data["grey"]
    from_file = _frame_rgba(data["dir"] / "grey.png")
    assert from_file[2] == rgba(grey)
    assert _frame_rgba(grey) == from_file
    assert _frame_rgba(np.asfortranarray(grey)) == from_file
    assert _frame_rgba(np.stack([grey] * 3, axis=-1)) == from_file


@pytest.mark.parametrize(
    "img, message",
    [
        (np.zeros((8, 8, 3), np.float32), "img: a float32 array of shape (8, 8, 3); expected uint8 pixels"),
        (np.zeros((8, 8, 3), np.uint16), "img: a uint16 array"),
        (np.zeros((8, 8, 4), np.uint8), "img: an array of shape (8, 8, 4) has 4 channels; expected an HxWx3 uint8 array"),
        (np.zeros((8,), np.uint8), "img: an array of shape (8,) (1 dimensions)"),
        (np.zeros((2, 8, 8, 3), np.uint8), "img: an array of shape (2, 8, 8, 3) (4 dimensions)"),
        (np.zeros((0, 8, 3), np.uint8), "img: an array of shape (0, 8, 3) has no pixels"),
        ([[0, 1], [2, 3]], "img: expected an HxWx3 uint8 array (RGB, or BGR with bgr=True), an HxW uint8 grey array or an image file path, got list"),
        (None, "got NoneType"),
    ],
)
def test_bad_images_are_refused_by_name(img, message):
    with pytest.raises(posefm.InputError) as e:
        _frame_rgba(img)
    assert message in str(e.value)


def test_a_missing_image_gives_the_cli_message(engine, data):
    missing = data["dir"] / "missing.png"
    want = cli_error("flow", "--weights", data["weights"], "--img1", missing, "--img2", data["paths"][0],
                     "--out", data["dir"] / "x.flo")
    with pytest.raises(posefm.InputError) as e:
        engine.flow(missing, data["paths"][0])
    assert str(e.value) == want


def test_images_of_two_sizes_are_refused(engine, data):
    with pytest.raises(posefm.InputError, match="the two images differ in size: 160x120 and 80x60"):
        engine.flow(data["frames"][0], data["frames"][1][::2, ::2])


@pytest.mark.parametrize(
    "K",
    [
        INTRINSICS,
        list(INTRINSICS),
        np.array(INTRINSICS, np.float32),
        np.array([200, 210, 80, 60], np.int64),
        np.array([[200, 0, 80], [0, 210, 60], [0, 0, 1]], np.float64, order="F"),
        [[200, 0, 80], [0, 210, 60], [0, 0, 1]],
        INTRINSICS + (0.1, -0.05, 0.001, 0.002),
        INTRINSICS + (0.1, -0.05, 0.001, 0.002, 0.01),
    ],
)
def test_intrinsics_in_every_accepted_form(engine, K):
    # odometry() takes the engine only for a valid K; closing gives it back.
    engine.odometry(K).close()


@pytest.mark.parametrize(
    "K, message",
    [
        ((200, 210, 80), "K: expected fx fy cx cy [k1 k2 p1 p2 [k3]] (4, 8 or 9 numbers), got 3"),
        ((200, -210, 80, 60), "focal lengths must be positive"),
        ((200, float("nan"), 80, 60), "focal lengths must be positive and all values finite"),
        ([[200, 1, 80], [0, 210, 60], [0, 0, 1]], "is not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]"),
        (np.eye(4), "K: shape (4, 4); expected (fx, fy, cx, cy"),
        (np.array(["a", "b", "c", "d"]), "K: a <U1 array; expected real numbers"),
        ({"fx": 200}, "K: expected (fx, fy, cx, cy[, k1, k2, p1, p2[, k3]]) in pixels, a 3x3 camera matrix or a calibration file path, got dict"),
    ],
)
def test_bad_intrinsics_are_refused_by_name(engine, K, message):
    with pytest.raises(posefm.InputError) as e:
        engine.odometry(K)
    assert message in str(e.value)


def test_a_bad_calibration_file_gives_the_cli_message(engine, data):
    bad = data["dir"] / "bad_calib.txt"
    bad.write_text("200 210 80\n")
    want = cli_error("run", "--weights", data["weights"], "--images", data["dir"] / "images", "--calib", bad,
                     "--out", data["dir"] / "bad_out")
    with pytest.raises(posefm.InputError) as e:
        engine.odometry(bad)
    assert str(e.value) == want


def test_a_streaming_engine_refuses_other_work_until_closed(engine, data):
    stream = engine.odometry(INTRINSICS)
    with pytest.raises(posefm.InputError, match="this Engine is streaming: close its Odometry first"):
        engine.flow(data["paths"][0], data["paths"][1])
    with pytest.raises(posefm.InputError, match="streaming"):
        engine.odometry(INTRINSICS)
    assert stream.poses.shape == (0, 4, 4) and stream.motions == [] and stream.frames == 0
    del stream  # garbage-collected, the stream gives the engine back
    engine.odometry(INTRINSICS).close()


def test_bad_weights_give_the_cli_message(data):
    bad = data["dir"] / "bad.safetensors"
    bad.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}")
    want = cli_error("inspect", bad)
    with pytest.raises(posefm.InputError) as e:
        posefm.Engine(bad)
    assert str(e.value) == want
    missing = data["dir"] / "none.safetensors"
    with pytest.raises(posefm.InputError) as e:
        posefm.Engine(missing)
    assert str(e.value) == cli_error("inspect", missing)


def test_bad_settings_give_the_cli_message(data):
    # The CLI refuses --samples 0 as a usage error, whose message holds the library's.
    code, _, err = cli("run", "--weights", data["weights"], "--images", data["dir"] / "images", "--calib",
                       data["calib"], "--out", data["dir"] / "bad_out", "--samples", "0", check=False)
    assert code == 2, err
    with pytest.raises(posefm.InputError) as e:
        posefm.Engine(data["weights"], samples=0)
    assert str(e.value) == "samples = 0: must be between 1 and 4096"
    assert f"'--samples <M>': expected a whole number of samples per pair; {e.value} (see --help)" in err
    with pytest.raises(posefm.InputError, match=r"steps \(num_t\) = 1: must be between 2 and 1000"):
        posefm.Engine(data["weights"], num_t=1)
    with pytest.raises(posefm.InputError, match="kernels='fast': expected auto, cpu, gpu, portable"):
        posefm.Engine(data["weights"], kernels="fast")


def test_an_unknown_adapter_is_a_gpu_error_with_the_cli_message(data):
    want = cli_error("flow", "--weights", data["weights"], "--img1", data["paths"][0], "--img2", data["paths"][1],
                     "--out", data["dir"] / "x.flo", "--adapter", "no-such-adapter")
    with pytest.raises(posefm.GpuError) as e:
        posefm.Engine(data["weights"], samples=SAMPLES, num_t=NUM_T, adapter="no-such-adapter")
    assert str(e.value) == want
    assert isinstance(e.value, posefm.PosefmError)


@pytest.mark.parametrize(
    "ref, message",
    [
        (np.zeros((3, 4)), "ref: an array of shape (3, 4); expected an (n, 4, 4) or (n, 3, 4) array"),
        (np.zeros((0, 4, 4)), "ref: an array of shape (0, 4, 4)"),
        (np.tile(np.eye(4), (3, 1, 1)) * 2, "ref[0]: the last row is [0.0, 0.0, 0.0, 2.0], expected [0, 0, 0, 1]"),
        (np.full((3, 3, 4), np.inf), "ref[0]: not every value is finite"),
        (np.tile(np.eye(4), (2, 1, 1)), "the ref array has 2 poses and the est array has 3"),
        (np.zeros((3, 4, 4), complex), "ref: a complex128 array; expected real numbers"),
        (3.0, "ref: expected an (n, 4, 4) or (n, 3, 4) array of camera poses, an Odometry stream or a trajectory file (TUM or KITTI), got float"),
    ],
)
def test_bad_trajectories_are_refused_by_name(data, ref, message):
    with pytest.raises(posefm.InputError) as e:
        posefm.eval.evaluate(ref, data["gt"])
    assert message in str(e.value)


def test_bad_eval_files_and_settings_give_the_cli_messages(data):
    d = data["dir"]
    missing = d / "missing.tum"
    want = cli_error("eval", "--ref", missing, "--est", d / "gt.tum")
    with pytest.raises(posefm.InputError) as e:
        posefm.eval.ate(missing, d / "gt.tum")
    # The CLI names the flag of a file it cannot read; the package has no flags.
    assert want == f"--ref {e.value}"
    want = cli_error("eval", "--ref", d / "gt.tum", "--est", d / "gt.kitti")
    with pytest.raises(posefm.InputError) as e:
        posefm.eval.rpe(d / "gt.tum", d / "gt.kitti")
    assert str(e.value) == want
    with pytest.raises(posefm.InputError, match="both must have timestamps"):
        posefm.eval.evaluate(d / "gt.kitti", d / "gt.tum")
    with pytest.raises(posefm.InputError, match="align='sim2': expected sim3, se3 or none"):
        posefm.eval.evaluate(data["gt"], data["gt"], align="sim2")
    with pytest.raises(posefm.InputError, match="max_diff=-1: must be a non-negative number of seconds"):
        posefm.eval.evaluate(data["gt"], data["gt"], max_diff=-1)
    with pytest.raises(posefm.InputError, match="format='csv'"):
        posefm.eval.evaluate(data["gt"], data["gt"], format="csv")


def test_an_array_against_a_tum_reference_takes_stamps(data):
    d, est = data["dir"], data["trajectory"].reshape(-1, 3, 4)
    # An array has no timestamps of its own: the message says how to give them.
    with pytest.raises(posefm.InputError) as e:
        posefm.eval.ate(d / "gt.tum", est)
    assert str(e.value) == (
        f"{d / 'gt.tum'} is TUM, associated by timestamp, but the est array has none: give stamps= "
        "(one time in seconds per pose), or the Odometry stream itself (its frames' stamps, else their indices)"
    )
    # With the frames' times, the run's poses give the figures of its trajectory.tum (whose
    # quaternions round the rotations a little).
    got = posefm.eval.evaluate(d / "gt.tum", est, stamps=[0, 1, 2])
    want = posefm.eval.evaluate(d / "gt.tum", data["out"] / "trajectory.tum")
    for a, b in [(got.ate, want.ate), (got.rpe_trans, want.rpe_trans), (got.rpe_rot_deg, want.rpe_rot_deg)]:
        assert a.rmse == pytest.approx(b.rmse, rel=1e-9, abs=1e-12)
    assert got.poses == want.poses == 3
    with pytest.raises(posefm.InputError, match=r"^stamps: 2 times for the 3 poses of est$"):
        posefm.eval.ate(d / "gt.tum", est, stamps=[0, 1])
    with pytest.raises(posefm.InputError, match=r"^stamps\[1\]: not a finite time$"):
        posefm.eval.ate(d / "gt.tum", est, stamps=[0, float("nan"), 2])
    with pytest.raises(posefm.InputError, match="KITTI, one pose per frame without timestamps: leave out stamps="):
        posefm.eval.ate(d / "gt.kitti", est, stamps=[0, 1, 2])
    with pytest.raises(posefm.InputError, match="est: a file has its own timestamps"):
        posefm.eval.ate(d / "gt.tum", d / "gt.tum", stamps=[0, 1, 2])


def test_stamps_are_given_to_every_frame_or_none(engine, data):
    # The first frame only starts the stream (no pair: no samples are drawn).
    with engine.odometry(data["calib"]) as stream:
        with pytest.raises(posefm.InputError, match=r"^stamp: expected a finite time in seconds$"):
            stream.push(data["paths"][0], stamp=float("nan"))
        stream.push(data["paths"][0], stamp=10.5)
        with pytest.raises(posefm.InputError, match=r"^frame 1 has no stamp= but frame 0 has one: give every frame a stamp, or none$"):
            stream.push(data["paths"][1])
        np.testing.assert_array_equal(stream.stamps, [10.5])
        assert stream.frames == 1
