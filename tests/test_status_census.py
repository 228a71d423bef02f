"""The daemon's own census in `glovedrv status`: threads by kind and the posture k-d trees in memory."""

from __future__ import annotations

import threading

from glovedrv.daemon.stats import ONE_SHOT_THREADS, thread_census
from glovedrv.temporal import posture_model


def test_thread_census_counts_one_shot_workers_apart_from_long_lived_threads():
    release = threading.Event()
    workers = [threading.Thread(target=release.wait, name="glovedrv-posture-trees", daemon=True),
               threading.Thread(target=release.wait, name="glovedrv-sink[udp]", daemon=True),
               threading.Thread(target=release.wait, daemon=True)]  # a default name: "Thread-N (wait)"
    before = thread_census()
    for t in workers:
        t.start()
    try:
        now = thread_census()
    finally:
        release.set()
        for t in workers:
            t.join(5)
    # (threads earlier tests left behind may end meanwhile: only the names started here are compared)
    def n(census, name):
        return census["by_name"].get(name, 0)

    assert "glovedrv-posture-trees" in ONE_SHOT_THREADS and "glovedrv-sink[udp]" not in ONE_SHOT_THREADS
    assert n(now, "glovedrv-posture-trees") >= 1 and n(now, "glovedrv-sink[udp]") == n(before, "glovedrv-sink[udp]") + 1
    one_shot = sum(n(now, name) for name in ONE_SHOT_THREADS)
    assert now["long_lived"] == now["total"] - one_shot  # the tree builder is counted apart
    assert n(now, "Thread") >= 1 and not any(name.startswith("Thread-") for name in now["by_name"])


def test_the_trees_census_answers_while_a_posture_model_build_holds_the_build_lock():
    done = threading.Event()
    out: list[dict] = []

    def ask() -> None:
        out.append(posture_model.trees_in_memory())
        done.set()

    with posture_model._BUILD_LOCK:  # a build in progress holds it for its whole run
        threading.Thread(target=ask, daemon=True).start()
        assert done.wait(5), "the status census waited for the build"
    assert set(out[0]) == {"trees", "mib", "budget_mib"} and out[0]["mib"] >= 0
