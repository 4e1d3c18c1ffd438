"""Benchmark: ``dphil busload`` exact on candump logs, against python-can in the same run (not a
test).

Four figures, each with its anchor measured in the same run:

1. speed: a 1,000,000-frame classical log (dphil's IDs and lengths, random payloads), analysed
   with exact stuffing (``analyse_log`` + ``report()``) against python-can's
   ``CanutilsLogReader`` only iterating the same file; median of ``--repeat`` runs each, the
   two alternating, and the ratio;
2. memory: peak resident memory (``VmHWM``) of a fresh process analysing a 10,000,000-frame
   log written to a temporary directory and deleted after, and of the same process after its
   imports only;
3. distinct IDs: time per frame for two logs alike but for the IDs (the same number of frames,
   all 29-bit IDs with 8 data bytes, so every line has the same length and the same bytes to
   parse and count): 16 and 20,000 distinct IDs; the analysis and the report (one row per ID
   and per channel) also on their own, and the JSON text of each report (``--json``) against
   ``json.dumps``; ``--clock cpu`` times these by the process's CPU time instead of the wall
   clock (steadier on a machine shared with other work);
4. CAN FD: ``--fd-frames`` FD frames of mixed lengths (every valid length 0..64, 11- and 29-bit
   IDs, BRS and ESI at random): the exact bit count alone, one frame at a time against the
   bit-by-bit reference it replaced (``framebits._fd_dynamic_stuff_reference``) and vectorised
   (``vbits.fd_bits``); and ``dphil busload`` on a candump log of them, against the code
   before (FD lines through the line parser, stuff bits one bit at a time), all in this run.

    python bench/bench_busload.py [--frames N] [--memory-frames N] [--fd-frames N]
                                  [--repeat N] [--stuffing exact|worst|none] [--skip-memory]
                                  [--only speed,memory,ids,fd] [--clock wall|cpu]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any
from unittest import mock

import can
import numpy as np

from dphil.busload import vectorised
from dphil.busload.linecols import Layout, layout
from dphil.busload.meter import BusLoadMeter, analyse_log
from dphil.busload.report import to_json
from dphil.busload.vbits import fd_bits
from dphil.canbus import framebits
from dphil.canbus.framebits import FD_LENGTHS, frame_bits

#: (CAN ID, data length) mix: commands, position, feedback, heartbeats, sync/acks.
MIX = (
    [(0x101 + i, 4) for i in range(7)]
    + [(0x120, 8)] * 3
    + [(0x181 + i, 8) for i in range(6)] * 3
    + [(0x701, 1), (0x702, 1), (0x010, 4), (0x681, 4), (0x682, 4)]
)
_HEX = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
_BATCH = 1_000_000


def _lines(t_us: np.ndarray, ids: np.ndarray, ext: bool, lengths: np.ndarray,
           data: np.ndarray) -> bytes:
    """``(seconds.micros) vcan0 ID#DATA`` lines as one bytes object, built with numpy."""
    idw = 8 if ext else 3
    size = 19 + 7 + idw + 1 + 2 * lengths + 1
    off = np.cumsum(size) - size
    buf = np.empty(int(size.sum()), dtype=np.uint8)
    sec, usec = t_us // 1_000_000, t_us % 1_000_000
    buf[off] = ord("(")
    for k in range(10):
        buf[off + 1 + k] = 48 + (sec // 10 ** (9 - k)) % 10
    buf[off + 11] = ord(".")
    for k in range(6):
        buf[off + 12 + k] = 48 + (usec // 10 ** (5 - k)) % 10
    for k, ch in enumerate(b") vcan0 "):
        buf[off + 18 + k] = ch
    for k in range(idw):
        buf[off + 26 + k] = _HEX[(ids >> (4 * (idw - 1 - k))) & 0xF]
    base = off + 26 + idw
    buf[base] = ord("#")
    for j in range(data.shape[1]):
        sel = lengths > j
        buf[base[sel] + 1 + 2 * j] = _HEX[data[sel, j] >> 4]
        buf[base[sel] + 2 + 2 * j] = _HEX[data[sel, j] & 0xF]
    buf[off + size - 1] = ord("\n")
    return buf.tobytes()


def write_log(path: Path, frames: int, seed: int = 1, ids: int | None = None) -> None:
    """A candump -L log of ``frames`` frames about 1 ms apart: dphil's mix of IDs and lengths
    (``ids`` None), or ``ids`` random 29-bit IDs with 8 data bytes."""
    rng = np.random.default_rng(seed)
    pool = None if ids is None else rng.choice(1 << 29, ids, replace=False)
    t_us = 1_700_000_000_000_000
    with path.open("wb") as fh:
        for lo in range(0, frames, _BATCH):
            n = min(_BATCH, frames - lo)
            t = t_us + np.cumsum(rng.integers(200, 1800, n))
            t_us = int(t[-1])
            if pool is None:
                pick = rng.integers(0, len(MIX), n)
                arb = np.array([m[0] for m in MIX])[pick]
                lengths = np.array([m[1] for m in MIX])[pick]
            else:
                arb, lengths = pool[rng.integers(0, len(pool), n)], np.full(n, 8)
            data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
            fh.write(_lines(t, arb, pool is not None, lengths, data))


def _time(fn: object) -> float:
    t0 = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - t0


def speed(log: Path, frames: int, repeat: int, stuffing: str) -> None:
    """dphil against CanutilsLogReader, alternating, median of ``repeat`` each."""
    ref, ours = [], []
    for _ in range(repeat):
        ref.append(_time(lambda: sum(1 for _ in can.CanutilsLogReader(str(log)))))
        ours.append(_time(lambda: analyse_log(log, stuffing=stuffing).report()))
    t_ref, t_ours = statistics.median(ref), statistics.median(ours)
    report = analyse_log(log, stuffing=stuffing).report()
    assert report.data["total"]["frames"] == frames
    print(f"python-can CanutilsLogReader, iterating only: {frames / t_ref:,.0f} frames/s "
          f"(median {t_ref:.2f} s of {repeat}: {', '.join(f'{t:.2f}' for t in ref)})")
    print(f"dphil busload, {stuffing} stuffing, parse + account + report: "
          f"{frames / t_ours:,.0f} frames/s (median {t_ours:.2f} s of {repeat}: "
          f"{', '.join(f'{t:.2f}' for t in ours)})")
    print(f"ratio dphil / python-can reader: {t_ref / t_ours:.2f}x faster")


_MEMORY = """
import sys
from dphil.busload.meter import BusLoadMeter, analyse_log
from dphil.busload.report import to_json

def hwm():  # peak resident set of this process image, kB (ru_maxrss survives exec on Linux)
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))

base = hwm()
report = analyse_log(sys.argv[1]).report()
print(report.data["total"]["frames"], base, hwm())
"""


def memory(tmp: Path, frames: int) -> None:
    """Peak RSS of a fresh process analysing a ``frames``-frame log (deleted after)."""
    log = tmp / "memory.log"
    t0 = time.perf_counter()
    write_log(log, frames, seed=2)
    size = log.stat().st_size
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _MEMORY, str(log)], check=True,
                         capture_output=True, text=True).stdout.split()
    t_run = time.perf_counter() - t0
    log.unlink()
    n, base, peak = (int(x) for x in out)
    assert n == frames
    print(f"memory, {frames:,} frames ({size / 1e6:.0f} MB log, written in {t_gen:.0f} s): "
          f"peak RSS {peak / 1024:.0f} MB (after imports {base / 1024:.0f} MB), "
          f"analysed in {t_run:.1f} s")


def distinct_ids(tmp: Path, frames: int, repeat: int,
                 clock: Callable[[], float] = time.perf_counter) -> None:
    """Time per frame with 16 and with 20,000 distinct 29-bit IDs, median of ``repeat``; the
    analysis and the report (one row per ID and per channel) also on their own; then the JSON
    text of each report (``to_json``, against ``json.dumps`` in this run)."""
    logs = {}
    for ids in (16, 20_000):
        logs[ids] = tmp / f"ids{ids}.log"
        write_log(logs[ids], frames, seed=3, ids=ids)
    sizes = {ids: log.stat().st_size for ids, log in logs.items()}
    assert sizes[16] == sizes[20_000], sizes  # like with like: same lines, only the IDs differ
    runs: dict[int, list[tuple[float, float]]] = {16: [], 20_000: []}
    reports = {}
    for _ in range(repeat):  # alternating, as the speed figures
        for ids, log in logs.items():
            t0 = clock()
            meter = analyse_log(log)
            t1 = clock()
            report = meter.report()
            runs[ids].append((t1 - t0, clock() - t1))
            assert report.data["total"]["frames"] == frames and len(report.data["ids"]) == ids
            reports[ids] = report.data
            del meter, report
    per_frame, analysis = {}, {}
    for ids, log in logs.items():
        log.unlink()
        total = statistics.median(a + r for a, r in runs[ids])
        analysis[ids] = statistics.median(a for a, _ in runs[ids])
        report_s = statistics.median(r for _, r in runs[ids])
        per_frame[ids] = total / frames
        print(f"{ids:>6} distinct 29-bit IDs, {frames:,} frames ({sizes[ids] / 1e6:.0f} MB): "
              f"{per_frame[ids] * 1e6:.3f} us/frame (median {total:.2f} s of {repeat}: "
              f"{', '.join(f'{a + r:.2f}' for a, r in runs[ids])}; analysis "
              f"{analysis[ids]:.3f} s, report {report_s:.3f} s)")
    print(f"per frame, 20,000 IDs / 16 IDs: {per_frame[20_000] / per_frame[16]:.2f} "
          f"(analysis alone {analysis[20_000] / analysis[16]:.2f})")
    texts = {ids: _alternate(max(1, min(repeat, 3)), now=partial(to_json, data),
                             std=partial(json.dumps, data, indent=2, allow_nan=False))
             for ids, data in reports.items()}
    assert all(to_json(data) == json.dumps(data, indent=2, allow_nan=False)
               for data in reports.values())
    print("JSON text of the report (--json), to_json / json.dumps: "
          + ", ".join(f"{ids:,} IDs {t['now']:.3f} s / {t['std']:.3f} s"
                      for ids, t in texts.items()))


# --- CAN FD -----------------------------------------------------------------------------------

FdFrame = tuple[int, bytes, bool, bool, bool]  # ID, data, extended, BRS, ESI


def fd_frames(count: int, seed: int = 4) -> list[FdFrame]:
    """``count`` CAN FD frames: every valid length alike, 11- and 29-bit IDs, BRS and ESI at
    random, random payloads."""
    rng = np.random.default_rng(seed)
    ext = rng.random(count) < 0.5
    arb = np.where(ext, rng.integers(0, 1 << 29, count), rng.integers(0, 1 << 11, count))
    lengths = rng.choice(np.array(FD_LENGTHS), count)
    flags = rng.integers(0, 4, count)
    payload = rng.integers(0, 256, (count, 64), dtype=np.uint8)
    return [(int(a), payload[i, :n].tobytes(), bool(e), bool(f & 1), bool(f & 2))
            for i, (a, n, e, f) in enumerate(zip(arb.tolist(), lengths.tolist(), ext.tolist(),
                                                 flags.tolist(), strict=True))]


def _scalar_bits(frames: list[FdFrame]) -> list[int]:
    return [frame_bits(a, d, is_extended=e, is_fd=True, bitrate_switch=b, error_state_indicator=s)
            for a, d, e, b, s in frames]


def _vector_bits(frames: list[FdFrame]) -> list[int]:
    """All frames through ``vbits.fd_bits``, a call per ID format and length."""
    out = np.zeros(len(frames), dtype=np.int64)
    groups: dict[tuple[bool, int], list[int]] = {}
    for i, (_, d, e, _, _) in enumerate(frames):
        groups.setdefault((e, len(d)), []).append(i)
    for (ext, n), idx in groups.items():
        arb = np.array([frames[i][0] for i in idx], dtype=np.int64)
        data = np.frombuffer(b"".join(frames[i][1] for i in idx), dtype=np.uint8)
        flags = np.array([(frames[i][3], frames[i][4]) for i in idx], dtype=bool)
        out[idx] = fd_bits(arb, ext, flags[:, 0], flags[:, 1], data.reshape(len(idx), n))[0]
    return out.tolist()


def write_fd_log(path: Path, frames: list[FdFrame]) -> None:
    """The frames as a candump -L log, 0.5 ms apart (``ID##<flags><data>``)."""
    with path.open("w") as fh:
        for k, (a, d, e, b, s) in enumerate(frames):
            ident = f"{a:08X}" if e else f"{a:03X}"
            fh.write(f"({1_700_000_000 + k * 0.0005:.6f}) can0 {ident}##{b | s << 1:X}"
                     f"{d.hex().upper()}\n")


def _classical_layouts_only(line: bytes) -> Layout | None:
    lay = layout(line)
    return None if lay is not None and lay.flags is not None else lay


def _old_fd_len2dlc(length: int) -> int:
    for code, valid in enumerate(FD_LENGTHS):
        if length <= valid:
            return code
    raise ValueError(f"CAN FD data length {length} exceeds 64 bytes")


def _old_meter_fd_bits(meter: BusLoadMeter, msg: can.Message) -> tuple[int, float]:
    """``BusLoadMeter.fd_bits`` as it was: the frame's bits, then its phases on their own."""
    bits = framebits.message_bits(msg, meter.stuffing)
    if meter.data_bitrate is None or not msg.bitrate_switch:
        return bits, 0.0
    _, data_bits = framebits.fd_phase_bits(
        int(msg.arbitration_id), bytes(msg.data or b""), is_extended=bool(msg.is_extended_id),
        error_state_indicator=bool(msg.error_state_indicator), stuffing=meter.stuffing)
    return bits, data_bits * (1.0 - meter.bitrate / meter.data_bitrate)


@contextmanager
def _fd_before() -> Iterator[None]:
    """The code before, in this process: CAN FD lines to the line parser (the vectorised reader
    took classical lines only), stuff bits counted one bit at a time, the DLC by a search, and
    a BRS frame's phases counted apart from its bits."""
    with mock.patch.object(framebits, "_fd_dynamic_stuff", framebits._fd_dynamic_stuff_reference), \
            mock.patch.object(framebits, "fd_len2dlc", _old_fd_len2dlc), \
            mock.patch.object(BusLoadMeter, "fd_bits", _old_meter_fd_bits), \
            mock.patch.object(vectorised, "layout", _classical_layouts_only):
        yield


def _alternate(repeat: int, **fns: Callable[[], object]) -> dict[str, float]:
    """Median seconds of each function, the functions run in turn ``repeat`` times."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            times[name].append(_time(fn))
    return {name: statistics.median(t) for name, t in times.items()}


def fd(tmp: Path, count: int, repeat: int) -> None:
    """CAN FD: bits alone (reference, tables, vectorised) and ``dphil busload`` (before, now)."""
    frames = fd_frames(count)
    with _fd_before():
        want = _scalar_bits(frames)
    assert _scalar_bits(frames) == want and _vector_bits(frames) == want
    repeat = max(1, min(repeat, 3))  # the reference takes seconds a run
    t = _alternate(repeat, ref=partial(_fd_before_call, _scalar_bits, frames),
                   now=partial(_scalar_bits, frames), vec=partial(_vector_bits, frames))
    print(f"CAN FD bits, {count:,} frames of mixed lengths (median of {repeat}): bit-by-bit "
          f"reference {count / t['ref']:,.0f} frames/s, stuffing tables {count / t['now']:,.0f} "
          f"frames/s ({t['ref'] / t['now']:.1f}x), vectorised {count / t['vec']:,.0f} frames/s "
          f"({t['ref'] / t['vec']:.0f}x)")
    log = tmp / "fd.log"
    write_fd_log(log, frames)
    variants: list[dict[str, Any]] = [{}, {"bitrate": 500_000, "data_bitrate": 2_000_000}]
    for kwargs in variants:
        with _fd_before():
            before = analyse_log(log, **kwargs).report().data
        assert analyse_log(log, **kwargs).report().data == before
        t = _alternate(repeat, before=partial(_fd_before_call, _busload, log, kwargs),
                       now=partial(_busload, log, kwargs))
        label = "with --data-bitrate 2M" if kwargs else "all bits nominal"
        print(f"dphil busload, CAN FD log of {count:,} frames, {label} (median of {repeat}): "
              f"before {count / t['before']:,.0f} frames/s, now {count / t['now']:,.0f} frames/s "
              f"({t['before'] / t['now']:.1f}x)")
    log.unlink()


def _busload(log: Path, kwargs: dict[str, Any]) -> None:
    analyse_log(log, **kwargs).report()


def _fd_before_call(fn: Callable[..., object], *args: object) -> object:
    with _fd_before():
        return fn(*args)


def main() -> int:
    """Run the benchmarks and print their figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--memory-frames", type=int, default=10_000_000)
    parser.add_argument("--fd-frames", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--stuffing", default="exact", choices=["exact", "worst", "none"])
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--only", default="speed,memory,ids,fd",
                        help="comma-separated subset of speed, memory, ids, fd")
    parser.add_argument("--clock", default="wall", choices=["wall", "cpu"],
                        help="ids: wall-clock time, or this process's CPU time (steadier on a "
                        "machine shared with other work)")
    args = parser.parse_args()
    only = set(args.only.split(","))
    if args.skip_memory:
        only.discard("memory")
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        if "speed" in only:
            log = tmp / "bench.log"
            t0 = time.perf_counter()
            write_log(log, args.frames)
            print(f"generated {args.frames:,} frames in {time.perf_counter() - t0:.1f} s ({log})")
            speed(log, args.frames, args.repeat, args.stuffing)
            log.unlink()
        if "memory" in only:
            memory(tmp, args.memory_frames)
        if "ids" in only:
            clock = time.perf_counter if args.clock == "wall" else time.process_time
            distinct_ids(tmp, args.frames, args.repeat, clock)
        if "fd" in only:
            fd(tmp, args.fd_frames, args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
