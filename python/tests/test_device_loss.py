"""A lost GPU device, injected for real (the device destroyed by the library's test hook): a
recovering stream gives the motions of an uninterrupted one; without recovery, GpuError."""

import numpy as np
import pytest

import posefm
from conftest import NUM_T, SAMPLES, SEED


def stream_motions(data, recover, fault=None):
    engine = posefm.Engine(data["weights"], samples=SAMPLES, num_t=NUM_T, seed=SEED)
    with engine.odometry(data["calib"], recover=recover) as stream:
        for i, path in enumerate(data["paths"]):
            if fault is not None and i == 1:
                stream._inject_device_loss(*fault)
            stream.push(path)
        recoveries = stream.recoveries
    # A closed stream keeps its record.
    assert stream.recoveries == recoveries
    return [m.samples for m in stream.motions], recoveries


@pytest.mark.parametrize("fault", [("readback", 1), ("submit", 2)])
def test_a_recovering_stream_gives_the_uninterrupted_motions(data, fault):
    want, none = stream_motions(data, True)
    assert none == []
    got, recoveries = stream_motions(data, True, fault)
    assert len(recoveries) == fault[1]
    frame, reason, adapter = recoveries[0]
    assert frame == 1 and "Destroyed" in reason and adapter
    np.testing.assert_array_equal(np.array(got), np.array(want))
    # The stream that recovered is the CLI's run too.
    np.testing.assert_array_equal(np.array(got), data["samples"])


def test_without_recovery_a_lost_device_raises_gpu_error(data):
    with pytest.raises(posefm.GpuError, match="device lost"):
        stream_motions(data, False, ("readback", 1))
