"""A process forked from one that has ray-cast with Embree gets a one-line error, not a hang.

Embree's task scheduler (oneTBB) does not survive ``fork``; the guard lives where every
Embree scene is made (``lidar_sim.meshes.embree_scene``). The scenario runs in a fresh
interpreter (this test process may have cast already), and every child has a timeout,
so a hang fails the test instead of hanging the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

SCRIPT = '''
import json
import multiprocessing as mp
import numpy as np
from lidar_sim import Actor, LidarSimError, LidarSpec, Scene, barrier_segments, cast_scan

SPEC = LidarSpec("flat", (2.0, 0.0, -2.0), 360, min_range=0.5, max_range=50.0,
                 range_noise_sigma=0.0)


def cast():
    """Points of a car 10 m ahead and a barrier (a moving and a static Embree scene)."""
    car = Actor(1, "Car", [10.0, 0.0, 0.75, 4.0, 1.8, 1.5, 0.0])
    scene = Scene([car], ground_z=0.0, structures=barrier_segments([[-30, 8], [30, 8]]))
    pose = np.eye(4)
    pose[2, 3] = 1.7
    return len(cast_scan(scene, SPEC, pose, rng=0).points)


def child(queue):
    try:
        queue.put(("points", cast()))
    except LidarSimError as error:
        queue.put(("error", str(error)))


def in_child(method):
    context = mp.get_context(method)
    queue = context.Queue()
    process = context.Process(target=child, args=(queue,))
    process.start()
    process.join(90)
    if process.is_alive():
        process.kill()
        return ["hung", None]
    return list(queue.get(timeout=5)) if not queue.empty() else ["exit", process.exitcode]


if __name__ == "__main__":
    seen = {"before": in_child("fork")}  # forked before any cast: a clean child
    seen["parent"] = ["points", cast()]
    seen["after"] = in_child("fork")
    seen["spawned"] = in_child("spawn")
    print(json.dumps(seen))
'''


def test_a_forked_child_of_a_casting_process_gets_the_error(tmp_path):
    script = tmp_path / "fork_after_cast.py"
    script.write_text(SCRIPT)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=REPO, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stdout + done.stderr
    seen = json.loads(done.stdout.splitlines()[-1])
    points = seen["parent"][1]
    assert points > 100
    # a child forked before the parent's first cast, and a spawned one, cast the same scan
    assert seen["before"] == ["points", points] and seen["spawned"] == ["points", points]
    kind, message = seen["after"]
    assert kind == "error", seen["after"]
    assert "forked" in message and "spawn" in message and "\n" not in message
