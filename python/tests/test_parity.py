"""Every entry point against the posefm command line on the same inputs: bit for bit."""

import numpy as np
import pytest

import posefm
from conftest import cli, cli_eval_json, read_flo, read_samples_csv


def test_odometry_gives_the_cli_run(engine, data):
    with engine.odometry(data["calib"]) as stream:
        assert stream.push(data["paths"][0]) is None
        motions = [stream.push(p) for p in data["paths"][1:]]
        assert stream.frames == len(data["paths"])
    assert [m.samples.tolist() for m in stream.motions] == [m.samples.tolist() for m in motions]
    # samples.csv: every sample, bit for bit (the CLI writes round-trip numbers).
    np.testing.assert_array_equal(np.array([m.samples for m in motions]), data["samples"])
    # motions.csv: pair,t0,t1, mean (6), std (6), NED.
    for m, row in zip(motions, data["motions"]):
        np.testing.assert_array_equal(m.mean, row[3:9])
        np.testing.assert_array_equal(m.std, row[9:15])
    # covariances.csv: pair,t0,t1, 36 values of the camera-frame covariance.
    for m, row in zip(motions, data["covariances"]):
        np.testing.assert_array_equal(m.covariance_camera.ravel(), row[3:])
        # The NED covariance is that of the samples (numpy's, ddof 0).
        np.testing.assert_allclose(m.covariance, np.cov(m.samples.T, ddof=0), rtol=1e-12, atol=1e-18)
    # trajectory.kitti: the composed camera poses.
    poses = stream.poses
    assert poses.shape == (3, 4, 4) and poses.dtype == np.float64
    np.testing.assert_array_equal(poses[:, :3, :].reshape(len(poses), 12), data["trajectory"])
    np.testing.assert_array_equal(poses[:, 3, :], np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    # Closed, the stream keeps its results and the engine is free again.
    with pytest.raises(posefm.InputError, match="closed"):
        stream.push(data["paths"][0])
    # The stream itself evaluates as `posefm eval --run` does: against a KITTI reference pose
    # by pose (trajectory.kitti), against a TUM one timed by its frames' indices, as the run's
    # trajectory.tum is (whose quaternions round the rotations a little).
    d, out = data["dir"], data["out"]
    np.testing.assert_array_equal(stream.stamps, [0.0, 1.0, 2.0])
    want = cli_eval_json("--ref", d / "gt.kitti", "--est", out / "trajectory.kitti")
    assert posefm.eval.evaluate(d / "gt.kitti", stream).json() == want
    got = posefm.eval.evaluate(d / "gt.tum", stream)
    assert got.json() == posefm.eval.evaluate(d / "gt.tum", stream.poses, stamps=stream.stamps).json()
    want = posefm.eval.evaluate(d / "gt.tum", out / "trajectory.tum")
    assert got.ate.rmse == pytest.approx(want.ate.rmse, rel=1e-9, abs=1e-12)
    assert got.rpe_rot_deg.rmse == pytest.approx(want.rpe_rot_deg.rmse, rel=1e-9, abs=1e-12)


def test_flow_gives_the_cli_flow(engine, data):
    flow = engine.flow(data["paths"][0], data["paths"][1])
    assert flow.shape == (112, 160, 2) and flow.dtype == np.float32
    np.testing.assert_array_equal(flow, data["flow"])


def test_strided_bgr_arrays_give_the_flow_of_the_files(engine, data):
    # BGR views with negative strides on the channel axis, inside a larger buffer.
    views = []
    for img in data["frames"][:2]:
        big = np.zeros((img.shape[0] * 2, img.shape[1] * 3, 3), np.uint8)
        big[::2, ::3] = img[..., ::-1]
        views.append(big[::2, ::3])
    assert not views[0].flags.c_contiguous
    flow = engine.flow(*views, bgr=True)
    np.testing.assert_array_equal(flow, data["flow"])


@pytest.mark.parametrize("align", ["sim3", "se3", "none"])
def test_eval_gives_the_cli_eval(data, align):
    d, est = data["dir"], data["out"] / "trajectory.kitti"
    want = cli_eval_json("--ref", d / "gt.kitti", "--est", est, "--align", align)
    # Files, as the CLI reads them; arrays, one pose per frame.
    assert posefm.eval.evaluate(d / "gt.kitti", est, align=align).json() == want
    traj = np.loadtxt(est, ndmin=2).reshape(-1, 3, 4)
    metrics = posefm.eval.evaluate(data["gt"], traj, align=align)
    assert metrics.json() == want
    ate = posefm.eval.ate(data["gt"], traj, align=align)
    rpe_t, rpe_r = posefm.eval.rpe(str(d / "gt.kitti"), traj, align=align)
    assert (ate.rmse, ate.mean, ate.median, ate.max, ate.std) == tuple(
        getattr(metrics.ate, k) for k in ("rmse", "mean", "median", "max", "std"))
    assert rpe_t.rmse == metrics.rpe_trans.rmse and rpe_r.rmse == metrics.rpe_rot_deg.rmse
    assert len(ate.errors) == 3 and len(rpe_t.errors) == 2
    if align != "sim3":
        assert metrics.scale == 1.0


def test_eval_of_tum_files_associates_by_timestamp(data):
    d, est = data["dir"], data["out"] / "trajectory.tum"
    for max_diff in ["0.01", "0"]:
        want = cli_eval_json("--ref", d / "gt.tum", "--est", est, "--max-diff", max_diff)
        assert posefm.eval.evaluate(d / "gt.tum", est, max_diff=float(max_diff)).json() == want
    want = cli_eval_json("--ref", d / "gt.tum", "--est", est, "--format", "tum")
    assert posefm.eval.evaluate(d / "gt.tum", est, format="tum").json() == want


def test_pose_arrays_of_every_dtype_and_layout(data):
    gt = data["gt"]
    est = np.loadtxt(data["out"] / "trajectory.kitti", ndmin=2).reshape(-1, 3, 4)
    want = posefm.eval.evaluate(gt, est).json()
    padded = np.zeros((3, 4, 4, 2))
    padded[..., 0] = gt
    for ref in [np.asfortranarray(gt), padded[..., 0], gt[:, :3, :].copy()]:
        assert posefm.eval.evaluate(ref, est).json() == want
    # float32 poses are evaluated at float32 precision: as their float64 values.
    g32 = gt.astype(np.float32)
    assert posefm.eval.evaluate(g32, est).json() == posefm.eval.evaluate(g32.astype(np.float64), est).json()
    # Integer poses are numbers too.
    ints = np.tile(np.eye(4, dtype=np.int32), (3, 1, 1))
    ints[:, 0, 3] = [0, 1, 3]
    ints[:, 1, 3] = [0, 2, 1]
    posefm.eval.evaluate(ints, est)


def test_kernel_set_and_half_weights_reach_the_engine_as_the_cli_flags(data):
    engine = posefm.Engine(data["weights"], kernels="portable", half_weights=True)
    assert engine.kernels == "portable" and engine.model == "posefm"
    out = data["dir"] / "half.flo"
    cli("flow", "--weights", data["weights"], "--img1", data["paths"][0], "--img2", data["paths"][1],
        "--out", out, "--kernels", "portable", "--half-weights")
    np.testing.assert_array_equal(engine.flow(*data["paths"][:2]), read_flo(out))


def test_tartanvo_gives_the_cli_motion_with_one_sample(data):
    d = data["dir"]
    weights = d / "tartanvo.safetensors"
    cli("synth-weights", "--variant", "tartanvo", "--seed", 3, "--out", weights)
    pair = d / "pair"
    pair.mkdir()
    for p in data["paths"][:2]:
        (pair / p.name).write_bytes(p.read_bytes())
    out = d / "tartanvo_out"
    cli("run", "--weights", weights, "--images", pair, "--calib", data["calib"], "--out", out)
    motion = posefm.Engine(weights).estimate(*data["frames"][:2], data["calib"])
    assert motion.samples.shape == (1, 6)
    np.testing.assert_array_equal(motion.samples, read_samples_csv(out / "samples.csv"))
    np.testing.assert_array_equal(motion.mean, motion.samples[0])
    assert not motion.covariance.any() and not motion.std.any()
