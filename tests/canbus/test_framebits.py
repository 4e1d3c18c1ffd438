"""Frame lengths on the wire against an independent bit-list implementation and known numbers."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus.framebits import (
    _FD_FOOTER_IFS,
    FD_LENGTHS,
    BitCounter,
    Stuffing,
    _fd_crc_field,
    _fd_dynamic_stuff,
    _fd_dynamic_stuff_reference,
    fd_len2dlc,
    fd_padded_len,
    fd_phase_bits,
    fd_stream,
    frame_bits,
    message_bits,
)
from tests.support.examples import examples

# --- independent reference: explicit bit lists, bit-wise CRC, explicit stuff-bit insertion ----


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def _crc15_bits(bits: list[int]) -> list[int]:
    crc = 0
    for b in bits:
        feedback = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return _bits(crc, 15)


def _stuffed(bits: list[int], count_trailing: bool = True) -> list[int]:
    out: list[int] = []
    last, run = None, 0
    for i, b in enumerate(bits):
        out.append(b)
        run = run + 1 if b == last else 1
        last = b
        if run == 5 and (count_trailing or i < len(bits) - 1):
            out.append(1 - b)
            last, run = 1 - b, 1
    return out


def _data_bits(data: bytes) -> list[int]:
    return [bit for byte in data for bit in _bits(byte, 8)]


def ref_classical(can_id: int, data: bytes, ext: bool, rtr: bool = False, dlc: int = 0) -> dict:
    n = 0 if rtr else len(data)
    code = dlc if rtr else n
    if ext:
        head = [0, *_bits(can_id >> 18, 11), 1, 1, *_bits(can_id & 0x3FFFF, 18), int(rtr), 0, 0]
    else:
        head = [0, *_bits(can_id, 11), int(rtr), 0, 0]
    head += _bits(code, 4)
    body = head + ([] if rtr else _data_bits(data))
    body += _crc15_bits(body)
    # can-utils / kernel closed forms, written out here on their own
    g = 34 if not ext else 54
    return {
        "none": len(body) + 13,
        "worst": (g + 8 * n - 1) // 4 + g + 8 * n + 13,
        "exact": len(_stuffed(body)) + 13,
    }


def ref_fd(can_id: int, data: bytes, ext: bool, brs: bool = False, esi: bool = False) -> dict:
    n = next(v for v in FD_LENGTHS if v >= len(data))
    payload = data.ljust(n, b"\0")
    code = FD_LENGTHS.index(n)
    if ext:
        head = [0, *_bits(can_id >> 18, 11), 1, 1, *_bits(can_id & 0x3FFFF, 18), 0]
    else:
        head = [0, *_bits(can_id, 11), 0, 0]
    head += [1, 0, int(brs), int(esi), *_bits(code, 4)]
    body = head + _data_bits(payload)
    crc_len = 17 if n <= 16 else 21
    crc_part = 4 + crc_len  # stuff count + CRC
    fixed = crc_part + 1 + crc_part // 4  # fixed stuff bits: one before, one per 4 bits
    tail = fixed + 1 + 2 + 7 + 3  # CRC delimiter, ACK, EOF, IFS
    L = len(body)
    return {
        "none": L + tail,
        "worst": L + (L - 1) // 4 + tail,
        "exact": len(_stuffed(body, count_trailing=False)) + tail,
    }


# --- hand-checked vectors (kernel can_frame_bits / can-utils canbusload) ---------------------

HAND = [
    # (id, ext, data length, mode, bits)
    (0x123, False, 8, "none", 111),
    (0x123, False, 8, "worst", 135),
    (0x123, True, 8, "none", 131),
    (0x123, True, 8, "worst", 160),
    (0x123, False, 0, "none", 47),
    (0x123, False, 0, "worst", 55),
    (0x123, True, 0, "none", 67),
    (0x123, True, 0, "worst", 80),
]


@pytest.mark.parametrize(("can_id", "ext", "n", "mode", "bits"), HAND)
def test_hand_vectors_classical(can_id: int, ext: bool, n: int, mode: str, bits: int) -> None:
    assert frame_bits(can_id, bytes(n), is_extended=ext, stuffing=mode) == bits


def test_hand_vector_exact_all_zero() -> None:
    # ID 0, DLC 0: 34 dominant bits SOF..CRC (the CRC of zeros is 0): a stuff bit after every 5
    # -> 6 stuff bits; 34 + 6 + 13 = 53.
    assert frame_bits(0, b"", stuffing="exact") == 53


def test_hand_vector_fd_kernel() -> None:
    # kernel can_frame_bits(true, false, false, true, 8) = 22 + 64 + 28 + 9 + 3
    assert frame_bits(0x123, bytes(8), is_fd=True, stuffing="none") == 126
    assert frame_bits(0x123, bytes(64), is_fd=True, is_extended=True, stuffing="none") == (
        41 + 512 + 33 + 12
    )


@pytest.mark.parametrize("ext", [False, True])
@pytest.mark.parametrize("n", range(9))
@pytest.mark.parametrize("mode", ["none", "worst", "exact"])
def test_classical_every_dlc(ext: bool, n: int, mode: str) -> None:
    for can_id, fill in ((0x000, 0x00), (0x7FF, 0xFF), (0x555, 0xAA), (0x0F0, 0x0F)):
        cid = can_id | (0x1ABCD000 if ext else 0)
        data = bytes([fill]) * n
        assert (
            frame_bits(cid, data, is_extended=ext, stuffing=mode)
            == ref_classical(cid, data, ext)[mode]
        )


@pytest.mark.parametrize("ext", [False, True])
@pytest.mark.parametrize("n", FD_LENGTHS)
@pytest.mark.parametrize("mode", ["none", "worst", "exact"])
def test_fd_every_length(ext: bool, n: int, mode: str) -> None:
    for fill in (0x00, 0xFF, 0x3C):
        cid = 0x1F0 | (0x1ABCD000 if ext else 0)
        data = bytes([fill]) * n
        got = frame_bits(cid, data, is_extended=ext, is_fd=True, bitrate_switch=True, stuffing=mode)
        assert got == ref_fd(cid, data, ext, brs=True)[mode]


@pytest.mark.parametrize("ext", [False, True])
@pytest.mark.parametrize("dlc", [0, 1, 8, 15])
def test_remote_frames(ext: bool, dlc: int) -> None:
    for mode in ("none", "worst", "exact"):
        got = frame_bits(0x2A5, is_extended=ext, is_remote=True, dlc=dlc, stuffing=mode)
        assert got == ref_classical(0x2A5, b"", ext, rtr=True, dlc=dlc)[mode]


@settings(max_examples=examples(300), deadline=None)
@given(
    st.booleans(),
    st.integers(0, 0x1FFFFFFF),
    st.binary(max_size=8),
)
def test_exact_random_classical(ext: bool, can_id: int, data: bytes) -> None:
    can_id = can_id if ext else can_id & 0x7FF
    ref = ref_classical(can_id, data, ext)
    got = frame_bits(can_id, data, is_extended=ext, stuffing="exact")
    assert got == ref["exact"]
    assert ref["none"] <= got <= ref["worst"]
    assert BitCounter("exact").classical(can_id, ext, False, len(data), data) == got


@settings(max_examples=examples(100), deadline=None)
@given(st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(max_size=64), st.booleans())
def test_exact_random_fd(ext: bool, can_id: int, data: bytes, brs: bool) -> None:
    can_id = can_id if ext else can_id & 0x7FF
    ref = ref_fd(can_id, data, ext, brs=brs)
    got = frame_bits(can_id, data, is_extended=ext, is_fd=True, bitrate_switch=brs)
    assert got == ref["exact"]
    assert ref["none"] <= got <= ref["worst"]


# --- CAN FD: the table-driven stuff count against the bit-by-bit one it replaced ----------------


def _fd_reference(can_id: int, data: bytes, ext: bool, brs: bool, esi: bool) -> tuple[int, int]:
    """(exact bits, data-phase bits with BRS) of an FD frame, stuff bits counted one bit at a
    time (the code before the stuffing tables), as frame_bits and fd_phase_bits define them."""
    n = fd_padded_len(len(data))
    stream, nbits = fd_stream(can_id, data, ext, brs, esi)
    total = nbits + _fd_dynamic_stuff_reference(stream, nbits) + _fd_crc_field(n) + _FD_FOOTER_IFS
    arb_bits = 36 if ext else 17
    stream, nbits = fd_stream(can_id, data, ext, True, esi)
    with_brs = nbits + _fd_dynamic_stuff_reference(stream, nbits) + _fd_crc_field(n)
    nominal = arb_bits + _fd_dynamic_stuff_reference(stream, nbits, split=arb_bits - 1) + 1
    return total, with_brs + _FD_FOOTER_IFS - (nominal + _FD_FOOTER_IFS)


def _runs(draw: st.DrawFn, n: int) -> bytes:
    """Payloads with long runs of equal bits (where the stuff bits are) as often as random."""
    kind = draw(st.sampled_from(["random", "zeros", "ones", "runs"]))
    if kind == "random":
        return draw(st.binary(min_size=n, max_size=n))
    if kind in ("zeros", "ones"):
        return bytes([0 if kind == "zeros" else 0xFF]) * n
    return bytes(draw(st.lists(st.sampled_from([0x00, 0xFF, 0x0F, 0xF0, 0x1F, 0xF8, 0x83]),
                               min_size=n, max_size=n)))


@st.composite
def fd_frames(draw: st.DrawFn) -> tuple[int, bytes, bool, bool, bool]:
    ext = draw(st.booleans())
    can_id = draw(st.sampled_from([0, 0x1FFFFFFF, 0x15555555, 0x0F0F0F0F]) | st.integers(
        0, 0x1FFFFFFF))
    n = draw(st.sampled_from([*FD_LENGTHS, 9, 13, 33, 63]))  # lengths in between are padded
    return can_id if ext else can_id & 0x7FF, _runs(draw, n), ext, draw(st.booleans()), draw(
        st.booleans())


@settings(max_examples=examples(400), deadline=None)
@given(fd_frames())
def test_fd_tables_equal_the_bit_by_bit_reference(frame: tuple[int, bytes, bool, bool, bool]
                                                  ) -> None:
    can_id, data, ext, brs, esi = frame
    total, data_phase = _fd_reference(can_id, data, ext, brs, esi)
    assert frame_bits(can_id, data, is_extended=ext, is_fd=True, bitrate_switch=brs,
                      error_state_indicator=esi) == total
    nominal, got = fd_phase_bits(can_id, data, is_extended=ext, error_state_indicator=esi)
    assert got == data_phase
    if brs:
        assert nominal + got == total


@settings(max_examples=examples(400), deadline=None)
@given(st.integers(1, 600).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, 2**n - 1))),
       st.integers(0, 80))
def test_fd_stuff_count_equals_the_reference_on_any_stream(stream: tuple[int, int],
                                                          split: int) -> None:
    nbits, value = stream
    assert _fd_dynamic_stuff(value, nbits, split) == _fd_dynamic_stuff_reference(value, nbits,
                                                                                 split)


def test_fd_len2dlc_table() -> None:
    for n in range(65):
        assert fd_len2dlc(n) == next(c for c, v in enumerate(FD_LENGTHS) if n <= v)
    with pytest.raises(ValueError, match="exceeds 64"):
        fd_len2dlc(65)


def test_message_bits_and_counter_agree() -> None:
    msgs = [
        can.Message(arbitration_id=0x101, data=b"\x12\x34\x56\x78"),
        can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(8)),
        can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=4),
        can.Message(arbitration_id=0x101, is_fd=True, data=bytes(range(20))),
    ]
    for mode in Stuffing:
        counter = BitCounter(mode)
        for m in msgs:
            assert counter(m) == message_bits(m, mode) == counter(m)  # second call: cached


def test_invalid_input() -> None:
    with pytest.raises(ValueError):
        frame_bits(1, bytes(9))
    with pytest.raises(ValueError):
        frame_bits(1, bytes(65), is_fd=True)
    with pytest.raises(ValueError):
        frame_bits(1, b"", stuffing="sometimes")
    with pytest.raises(ValueError):
        message_bits(can.Message(is_error_frame=True))
