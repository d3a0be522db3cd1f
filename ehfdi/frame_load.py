"""The load one message puts on a classic CAN bus (standard 11-bit data frames): the bits
of a frame and its share of the bit rate at its cycle (``ehfdi/bus_budget.py``'s module
doc). The device profiles (``ehfdi/profiles/``) list their frames with these."""

from dataclasses import dataclass

from cantools.database.can import Database


@dataclass(frozen=True, slots=True)
class MessageLoad:
    """Bus load of one message: bits per frame and percent of the bit rate."""

    frame_id: str
    dlc: int
    send_type: str
    cycle_ms: float | None
    bits_nominal: int
    bits_worst: int
    nominal_percent: float
    worst_percent: float


def frame_bits(dlc: int) -> tuple[int, int]:
    """Return (nominal, worst-case stuffed) bits of a classic standard data frame."""
    nominal = 47 + 8 * dlc
    return nominal, nominal + (34 + 8 * dlc - 1) // 4


def message_loads(db: Database, bitrate: float) -> dict[str, MessageLoad]:
    """Return message name -> its load, in frame id order."""
    loads = {}
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        nominal, worst = frame_bits(m.length)
        cycle = float(m.cycle_time) if m.cycle_time else None
        rate_hz = 1000.0 / cycle if cycle else 0.0
        loads[m.name] = MessageLoad(
            frame_id=f"0x{m.frame_id:03X}", dlc=m.length, send_type=str(m.send_type),
            cycle_ms=cycle, bits_nominal=nominal, bits_worst=worst,
            nominal_percent=round(100.0 * nominal * rate_hz / bitrate, 4),
            worst_percent=round(100.0 * worst * rate_hz / bitrate, 4),
        )
    return loads


#: the DBC messages a CiA 408 bus carries: the service's own, and the machine's permission
#: for the active tests (its controller is a node of that bus too)
SERVICE_MESSAGES = ("SERVICE_STATUS", "FAULT_STATUS", "FAULT_ESTIMATE", "FAULT_CONFIDENCE",
                    "MACHINE_STATUS")


def frame_load(frame_id: int, dlc: int, cycle_ms: float, bitrate: float) -> MessageLoad:
    """One cyclic frame of ``dlc`` bytes every ``cycle_ms``."""
    nominal, worst = frame_bits(dlc)
    rate_hz = 1000.0 / cycle_ms
    return MessageLoad(frame_id=f"0x{frame_id:03X}", dlc=dlc, send_type="Cyclic",
                       cycle_ms=cycle_ms, bits_nominal=nominal, bits_worst=worst,
                       nominal_percent=round(100.0 * nominal * rate_hz / bitrate, 4),
                       worst_percent=round(100.0 * worst * rate_hz / bitrate, 4))


