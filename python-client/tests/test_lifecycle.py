"""The embedded server never outlives its env: close(), garbage collection, interpreter exit,
and the Python process being killed."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
from conftest import cleanup_dead_nodes

from halfcar_gym import HalfCarEnv, HalfCarVectorEnv
from halfcar_gym._client import pid_alive


def wait_dead(pid: int, timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not pid_alive(pid):
            return True
        time.sleep(0.02)
    return not pid_alive(pid)


def test_close_stops_the_server() -> None:
    env = HalfCarVectorEnv(4)
    pid = env.server_pid
    assert pid is not None and pid_alive(pid)
    env.reset(seed=0)
    env.close()
    assert wait_dead(pid)
    env.close()  # idempotent


def test_garbage_collection_stops_the_server() -> None:
    env = HalfCarEnv()
    pid = env.server_pid
    env.reset(seed=0)
    del env
    gc.collect()
    assert pid is not None and wait_dead(pid)


def test_env_made_on_a_short_lived_thread_keeps_its_server() -> None:
    box: list[HalfCarEnv] = []
    t = threading.Thread(target=lambda: box.append(HalfCarEnv()))
    t.start()
    t.join(timeout=30)
    env = box[0]
    try:
        time.sleep(0.2)  # the thread is gone; the parent-death signal must not have fired
        assert pid_alive(env.server_pid)  # type: ignore[arg-type]
        env.reset(seed=0)
        env.step(np.zeros(2, np.float32))
    finally:
        env.close()


CHILD = textwrap.dedent(
    """
    import sys, time, halfcar_gym
    env = halfcar_gym.HalfCarVectorEnv(2)
    env.reset(seed=0)
    print(env.server_pid, flush=True)
    if sys.argv[1] == "exit":
        sys.exit(0)   # interpreter exit without close()
    time.sleep(60)    # to be killed
    """
)


def spawn_child(mode: str) -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-c", CHILD, mode], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()
    assert line.strip().isdigit(), line
    return p, int(line)


def test_interpreter_exit_stops_the_server() -> None:
    p, pid = spawn_child("exit")
    assert p.wait(timeout=30) == 0
    assert wait_dead(pid)


def test_killed_python_process_stops_the_server() -> None:
    p, pid = spawn_child("sleep")
    assert pid_alive(pid)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    assert wait_dead(pid), "server outlived its SIGKILLed Python parent"
    cleanup_dead_nodes()  # the killed client's own node
