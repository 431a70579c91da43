"""Benchmark: STANAG codec encode/decode µs per message (median) and 6-message datagrams."""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

from uastb.stanag import Envelope, decode_body, decode_datagram, encode_body, encode_datagram

UAV, GCS = 0x07000101, 0x0700FF01
SAMPLES: dict[int, dict[str, object]] = {
    4000: {
        "time_stamp_s": 830_758_364.0,
        "latitude_rad": 0.6,
        "longitude_rad": 1.2,
        "altitude_m": 1500.0,
        "altitude_type": 3,
        "u_speed_mps": 30.0,
        "v_speed_mps": 2.0,
        "w_speed_mps": -0.5,
        "u_accel_mps2": 0.1,
        "v_accel_mps2": 0.0,
        "w_accel_mps2": 0.0,
        "roll_rad": 0.05,
        "pitch_rad": 0.02,
        "heading_rad": 1.1,
        "roll_rate_radps": 0.0,
        "pitch_rate_radps": 0.0,
        "turn_rate_radps": 0.01,
        "magnetic_variation_rad": 0.05,
    },
    16002: {"time_stamp_s": 12.5},
    43: {
        "time_stamp_s": 12.5,
        "altitude_command_type": 1,
        "commanded_altitude_m": 1500.0,
        "heading_command_type": 1,
        "commanded_heading_rad": 1.0,
        "commanded_speed_mps": 30.0,
        "speed_type": 1,
    },
    802: {
        "time_stamp_s": 12.5,
        "waypoint_number": 3,
        "waypoint_to_latitude_rad": 0.6,
        "waypoint_to_longitude_rad": 1.2,
        "waypoint_to_altitude_m": 1500.0,
        "waypoint_to_speed_mps": 30.0,
        "next_waypoint": 4,
    },
    50004: {
        "time_stamp_s": 12.5,
        "track_id": "OBS-12",
        "latitude_rad": 0.6,
        "longitude_rad": 1.2,
        "velocity_north_mps": 3.0,
        "velocity_east_mps": -4.0,
        "radius_m": 250.0,
        "is_uav": 0,
    },
}


def median_us(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Median over `repeats` runs of the mean time of `number` calls, in µs."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--number", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    n, r = args.number, args.repeats
    print(f"{'message':>10} {'fields':>6} {'bytes':>5} {'encode µs':>10} {'decode µs':>10}")
    for number, values in SAMPLES.items():
        body = encode_body(number, values)
        enc = median_us(lambda nb=number, v=values: encode_body(nb, v), n, r)
        dec = median_us(lambda nb=number, b=body: decode_body(nb, b), n, r)
        print(f"{'#' + str(number):>10} {len(values):>6} {len(body):>5} {enc:>10.2f} {dec:>10.2f}")
    envs = [Envelope(UAV, GCS, 4000, SAMPLES[4000]) for _ in range(6)]
    mixed = [Envelope(UAV, GCS, k, v) for k, v in SAMPLES.items()] + [envs[0]]
    for label, batch in (("6× #4000", envs), ("6 mixed", mixed)):
        data = encode_datagram(batch)
        enc = median_us(lambda b=batch: encode_datagram(b), n // 4, r)
        dec = median_us(lambda d=data: decode_datagram(d), n // 4, r)
        print(f"datagram {label:>9}: {len(data)} B, encode {enc:.1f} µs, decode {dec:.1f} µs")


if __name__ == "__main__":
    main()
