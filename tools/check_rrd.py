#!/usr/bin/env python3
"""Reads Rerun recordings with rerun-sdk (an independent reader of the .rrd format).

check_rrd.py session SESSION.rrd SAMPLES.json
    Every scalar channel of the recording equals the stored samples (SAMPLES.json is
    GET /api/sessions/{id}/samples, every channel, no decimation), tick by tick, and the
    file carries the device's blueprint (viewer layout).
check_rrd.py live LIVE.rrd CHANNEL MIN_ROWS
    The live recording holds at least MIN_ROWS values of CHANNEL.
Prints what it compared; exits non-zero on any difference.
"""
import json
import subprocess
import sys

import numpy as np
import rerun as rr


def scalar_column(recording, entity):
    view = recording.view(index="tick", contents=entity)
    table = view.select().read_all()
    name = f"{entity}:Scalars:scalars"
    if name not in table.column_names:
        raise SystemExit(f"{entity}: no scalar column in the recording ({table.column_names})")
    ticks = table.column("tick").to_numpy().astype(np.int64)
    values = np.array(
        [v[0] if v is not None and len(v) else np.nan for v in table.column(name).to_pylist()],
        dtype=np.float64,
    )
    order = np.argsort(ticks, kind="stable")
    return ticks[order], values[order]


def check_session(rrd_path, samples_path):
    with open(samples_path) as f:
        window = json.load(f)
    recording = rr.dataframe.load_recording(rrd_path)
    t_s = np.array(window["t_s"], dtype=np.float64)
    compared = 0
    for series in window["series"]:
        entity = "/" + series["name"]
        stored = np.array([np.nan if v is None else v for v in series["values"]], dtype=np.float32)
        ticks, values = scalar_column(recording, entity)
        if len(values) != len(stored):
            raise SystemExit(f"{entity}: {len(values)} values in the recording, {len(stored)} stored")
        # Ticks count from the session's first tick, one per millisecond of session time.
        steps = np.round(np.diff(t_s) * 1000.0).astype(np.int64)
        if not np.array_equal(np.diff(ticks), steps):
            raise SystemExit(f"{entity}: the recording's ticks do not follow the stored times")
        as_f32 = values.astype(np.float32)
        same = (as_f32 == stored) | (np.isnan(as_f32) & np.isnan(stored))
        if not same.all():
            i = int(np.argmin(same))
            raise SystemExit(f"{entity}: value {i} is {values[i]} in the recording, {stored[i]} stored")
        compared += len(values)
    print(f"check_rrd: {len(window['series'])} channels, {compared} values equal to the stored samples")
    # The viewer layout travels in the same file, as a blueprint store.
    printed = subprocess.run(["rerun", "rrd", "print", rrd_path], capture_output=True, text=True, check=True)
    if "kind: Blueprint" not in printed.stdout:
        raise SystemExit("the recording carries no blueprint")
    print("check_rrd: the recording carries its blueprint")


def check_live(rrd_path, channel, min_rows):
    recording = rr.dataframe.load_recording(rrd_path)
    ticks, values = scalar_column(recording, "/" + channel)
    if len(values) < min_rows:
        raise SystemExit(f"{channel}: {len(values)} live values, expected at least {min_rows}")
    if np.any(np.diff(ticks) <= 0):
        raise SystemExit(f"{channel}: live ticks not increasing")
    print(f"check_rrd: live {channel}: {len(values)} values, ticks {ticks[0]}..{ticks[-1]}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "session":
        check_session(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 5 and sys.argv[1] == "live":
        check_live(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        raise SystemExit(__doc__)
