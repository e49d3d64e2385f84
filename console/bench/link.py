"""Benchmark rows for the device link: a 1 kHz exchange with the emulated slave over loopback.

One run (3 s) feeds every row: the console side steps a :class:`~console.link.udp_slave.UdpSlave` at 1 kHz
(paced as the loop's runner paces, sleep then spin) against ``python -m console emulate --role slave`` in
its own process (``--realtime``: SCHED_FIFO where permitted, as a device's servo loop would run). Round
trips are the protocol's own (send time echoed, kernel receive time stamp), all samples of the run.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time

import numpy as np

from console.bench import row

RUN_S = 3.0
_SPIN_S = 3e-4
_result: dict | None = None


def _cpu_s(pid: int) -> float:
    """User + system CPU of a process (Linux /proc), seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _exchange() -> dict:
    global _result
    if _result is not None:
        return _result
    from console.link.udp_slave import UdpSlave
    from console.net import free_port

    port = free_port()  # a TCP port free a moment ago: the UDP one of the same number almost surely is
    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "emulate", "--role", "slave", "--port", str(port), "--realtime"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        if not select.select([proc.stdout], [], [], 60.0)[0] or "emulated" not in proc.stdout.readline():
            raise RuntimeError("the emulator did not start")
        T = np.eye(4)
        T[:3, 3] = (0.0, 0.0, 0.10)
        slave = UdpSlave("127.0.0.1", port, dt_s=1e-3, T_home=T, gripper_home_m=0.004)
        link = slave._link
        protocol = [0.0]

        def timed(fn):
            def wrapper(*args):
                c0 = time.thread_time()
                try:
                    return fn(*args)
                finally:
                    protocol[0] += time.thread_time() - c0

            return wrapper

        link.send, link.poll = timed(link.send), timed(link.poll)
        try:
            n = round(RUN_S / 1e-3)
            cpu_step = 0.0
            emu0 = _cpu_s(proc.pid)
            rx0 = slave.link_health()["counters"]["rx"]
            t0 = t_next = time.perf_counter()
            for _ in range(n):
                c0 = time.thread_time()
                slave.step()
                cpu_step += time.thread_time() - c0
                t_next += 1e-3
                remaining = t_next - time.perf_counter()
                if remaining > _SPIN_S:
                    time.sleep(remaining - _SPIN_S)
                while time.perf_counter() < t_next:
                    pass
            wall = time.perf_counter() - t0
            health = slave.link_health()
            rtt = slave._link.stats.rtt_samples_ms()
        finally:
            slave.close()
        _result = {
            "rate_hz": (health["counters"]["rx"] - rx0) / wall,
            "rtt_p50_ms": float(np.percentile(rtt, 50)),
            "rtt_p99_ms": float(np.percentile(rtt, 99)),
            "step_cpu_us": cpu_step / n * 1e6,
            "protocol_cpu_us": protocol[0] / n * 1e6,
            "emulator_cpu_pct": 100.0 * (_cpu_s(proc.pid) - emu0) / wall,
            "loss": health["loss"],
        }
        return _result
    finally:
        proc.terminate()
        proc.wait(10)


@row("link: 1 kHz exchange over loopback, achieved rate", unit="Hz", op=">=", target=990.0, group="link")
def exchange_rate_hz() -> float:
    """Telemetry datagrams answered per second while the console sends one command per 1 ms tick."""
    return _exchange()["rate_hz"]


@row("link: round trip over loopback, p50", unit="ms", op="<=", target=0.5, group="link")
def rtt_p50_ms() -> float:
    return _exchange()["rtt_p50_ms"]


@row("link: round trip over loopback, p99", unit="ms", op="<=", target=1.0, group="link")
def rtt_p99_ms() -> float:
    return _exchange()["rtt_p99_ms"]


@row("link: console-side protocol CPU per exchange", unit="us", op="<=", target=100.0, group="link")
def protocol_cpu_us() -> float:
    """Encode and send one command; drain, validate, sequence-check and decode the telemetry: at most a
    tenth of the 1 ms tick. Includes the kernel's loopback delivery, which runs in the sender's context and
    wakes the emulator (in one process, without the wake-up, it is ~17 us)."""
    return _exchange()["protocol_cpu_us"]


@row("link: linked slave step CPU", unit="us", op="<=", target=250.0, group="link")
def step_cpu_us() -> float:
    """One UdpSlave.step: the protocol plus the parallel-stage forward kinematics of the measured actuators
    (the in-process SlaveArm.step computes the same kinematics, and its plant)."""
    return _exchange()["step_cpu_us"]


@row("link: emulator CPU at 1 kHz", unit="% core", op="<=", target=50.0, group="link")
def emulator_cpu_pct() -> float:
    """The emulated slave's process: its plant at 1 kHz plus answering every command."""
    return _exchange()["emulator_cpu_pct"]
