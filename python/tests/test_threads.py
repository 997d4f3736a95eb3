"""Two engines in two threads, the GIL released while the GPU works, and Ctrl-C."""

import subprocess
import sys
import textwrap
import threading
import time

import numpy as np

import posefm
from conftest import INTRINSICS, NUM_T, SAMPLES, SEED


def test_two_engines_in_two_threads_give_the_cli_samples(data):
    """Each engine's first pair is the CLI's pair 0 (same seed), whatever runs beside it."""
    a, b = data["frames"][:2]
    ks = [INTRINSICS, np.array([[200, 0, 80], [0, 210, 60], [0, 0, 1]], np.float32, order="F")]
    results, errors = {}, []

    def work(i):
        try:
            engine = posefm.Engine(data["weights"], samples=SAMPLES, num_t=NUM_T, seed=SEED)
            results[i] = engine.estimate(a, b, ks[i])
        except Exception as e:  # reported below, in the test's thread
            errors.append(e)

    ticks = 0
    done = threading.Event()

    def ticker():
        nonlocal ticks
        while not done.is_set():
            ticks += 1
            time.sleep(0.01)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    tick = threading.Thread(target=ticker)
    start = time.perf_counter()
    tick.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    done.set()
    tick.join()
    elapsed = time.perf_counter() - start
    assert not errors, errors
    for i in range(2):
        np.testing.assert_array_equal(results[i].samples, data["samples"][0])
    # Python kept running while both engines worked: the GIL was released (on lavapipe the
    # pairs take seconds; the bound only applies when the work took long enough to tell).
    print(f"two engines: {elapsed:.1f} s, {ticks} ticks of the Python thread beside them")
    if elapsed > 1.0:
        assert ticks > 10 * elapsed, (ticks, elapsed)


def test_ctrl_c_interrupts_a_call_and_the_engine_goes_on(data):
    script = textwrap.dedent(
        f"""
        import os, signal, threading, time
        import posefm
        engine = posefm.Engine({str(data['weights'])!r}, samples=2, num_t=2)
        a, b = {str(data['paths'][0])!r}, {str(data['paths'][1])!r}
        sent = []
        def interrupt():
            sent.append(time.perf_counter())
            os.kill(os.getpid(), signal.SIGINT)
        # Python installs no handler where SIGINT was ignored at start (a background job).
        signal.signal(signal.SIGINT, signal.default_int_handler)
        threading.Timer(0.5, interrupt).start()
        start = time.perf_counter()
        try:
            while time.perf_counter() - start < 120:
                engine.flow(a, b)
            print("not interrupted")
        except KeyboardInterrupt:
            print(f"interrupted after {{time.perf_counter() - sent[0]:.3f}} s")
        flow = engine.flow(a, b)
        print("then", flow.shape)
        """
    )
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    print(p.stdout, p.stderr)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("interrupted after "), p.stdout
    assert lines[1] == "then (112, 160, 2)", p.stdout
