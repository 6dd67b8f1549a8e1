"""What the package's long calls leave to other Python threads, and what a Python controller's
suite costs (docs/python.md): a thread that sleeps 1 ms and counts runs beside the vector env's
construction and 20 steps of 65 536 envs, then ``evaluate(callable, suite=True)`` is timed three
times, then a SIGINT is sent 1.0 s into the suite of a controller that sleeps 0.5 ms per call and
the time ``KeyboardInterrupt`` arrives is printed. Run with the package's venv:
``target/python-venv/bin/python deploy/python_threads.py`` (``deploy/python-test.sh`` builds it).
"""

import os
import signal
import threading
import time

import numpy as np

import quadgain


class Ticker:
    """Counts the 1 ms sleeps a second thread completes while the block runs."""

    def __enter__(self):
        self.ticks, self._stop = 0, False
        self._thread = threading.Thread(target=self._run)
        self._thread.start()
        self._t0 = time.perf_counter()
        return self

    def _run(self):
        while not self._stop:
            time.sleep(0.001)
            self.ticks += 1

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self._t0
        self._stop = True
        self._thread.join()


def main():
    with Ticker() as t:
        quadgain.QuadGainVectorEnv(1024, plant="real", task="mix", reward="baseline_normalised")
    print(f"QuadGainVectorEnv(1024, real, mix): {t.seconds:.2f} s, the other thread ticked {t.ticks} times")
    venv = quadgain.QuadGainVectorEnv(65536)
    venv.reset(seed=0)
    actions = np.zeros((65536, 6))
    with Ticker() as t:
        for _ in range(20):
            venv.step(actions)
    print(f"20 steps of 65536 envs: {t.seconds:.2f} s, the other thread ticked {t.ticks} times")
    zeros = np.zeros(6)
    for _ in range(3):
        t0 = time.perf_counter()
        quadgain.evaluate(lambda obs: zeros, suite=True)
        print(f"evaluate(callable, suite=True): {time.perf_counter() - t0:.2f} s")

    def slow(obs):
        time.sleep(0.0005)
        return zeros

    threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    t0 = time.perf_counter()
    try:
        quadgain.evaluate(slow, suite=True)
        print("SIGINT at 1.0 s: the suite ended without KeyboardInterrupt")
    except KeyboardInterrupt:
        print(f"SIGINT at 1.0 s: KeyboardInterrupt at {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
