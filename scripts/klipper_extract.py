#!/usr/bin/env python3
"""Compact extract of a Klipper batch-mode run (docs/links.md, "Klipper").

Reads parsedump.py's text of klippy's serial output and the printer.cfg it ran with, and
writes JSON: for each marker (an output_pin the batch job sets at each layer boundary) its
time and the step position of every stepper, and the time of the last step. Step positions
are counted from the marker just after G28, where Klipper has set every axis to its
position_endstop (the manual steppers and extruders start at 0).

usage: klipper_extract.py PRINTER_CFG PARSEDUMP_TXT MARKER_PIN OUT.json [KEY=VALUE...]
"""
import configparser
import json
import re
import sys

CLOCK_FREQ = 50_000_000  # the linux-process MCU (its dictionary's CLOCK_FREQ)


def stepper_sections(cfg_path):
    parser = configparser.RawConfigParser(strict=False, inline_comment_prefixes=("#", ";"))
    parser.read(cfg_path)
    result = {}
    for section in parser.sections():
        s = parser[section]
        if "step_pin" not in s:
            continue
        full_steps = int(s.get("full_steps_per_rotation", "200"))
        microsteps = int(s["microsteps"])
        rotation = float(s["rotation_distance"])
        gear = 1.0
        if "gear_ratio" in s:
            for pair in s["gear_ratio"].split(","):
                a, b = pair.split(":")
                gear *= float(a) / float(b)
        name = section.split()[-1]
        result[s["step_pin"].strip()] = {
            "name": name,
            "steps_per_unit": full_steps * microsteps * gear / rotation,
            "position_endstop": float(s.get("position_endstop", "0")),
        }
    return result


def unwrap(clock32, reference):
    """The 64-bit clock nearest `reference` whose low 32 bits are clock32."""
    base = reference - (reference & 0xFFFFFFFF)
    best = None
    for candidate in (base - 2**32 + clock32, base + clock32, base + 2**32 + clock32):
        if best is None or abs(candidate - reference) < abs(best - reference):
            best = candidate
    return best


def main():
    cfg_path, dump_path, marker_pin, out_path = sys.argv[1:5]
    extra = {}
    for arg in sys.argv[5:]:
        key, value = arg.split("=", 1)
        try:
            extra[key] = float(value)
        except ValueError:
            extra[key] = value
    sections = stepper_sections(cfg_path)
    oid_stepper = {}
    marker_oid = None
    last_clock = {}  # oid -> 64-bit clock of its last step
    direction = {}
    position = {}  # oid -> steps, counted from power-on
    markers = []  # (64-bit clock, {oid: steps at that clock})
    pending_markers = []  # 64-bit clocks of markers not yet reached by every stepper
    newest = 0  # latest 64-bit clock seen, for unwrapping
    steps_log = []  # (oid, first clock, interval, add, count, sign) per queue_step, in order

    for line in open(dump_path):
        fields = line.split()
        if not fields:
            continue
        cmd = fields[0]
        args = dict(f.split("=", 1) for f in fields[1:] if "=" in f)
        if cmd == "config_stepper":
            pin = args["step_pin"].split("/")[-1]
            oid_stepper[int(args["oid"])] = sections[pin]
            last_clock[int(args["oid"])] = 0
            direction[int(args["oid"])] = 1
            position[int(args["oid"])] = 0
        elif cmd == "config_digital_out" and args["pin"].split("/")[-1] == marker_pin:
            marker_oid = int(args["oid"])
        elif cmd == "set_next_step_dir":
            direction[int(args["oid"])] = 1 if args["dir"] == "1" else -1
        elif cmd == "reset_step_clock":
            oid = int(args["oid"])
            last_clock[oid] = unwrap(int(args["clock"]), newest)
        elif cmd == "queue_step":
            oid = int(args["oid"])
            interval, count, add = int(args["interval"]), int(args["count"]), int(args["add"])
            first = last_clock[oid] + interval
            # Steps at first, first + (interval + add), ...: the last one in closed form.
            last = first + (count - 1) * interval + add * (count - 1) * count // 2
            steps_log.append((oid, first, interval, add, count, direction[oid]))
            last_clock[oid] = last
            newest = max(newest, last)
        elif cmd == "queue_digital_out" and marker_oid is not None and int(args["oid"]) == marker_oid:
            markers.append(unwrap(int(args["clock"]), newest))

    # Step positions at each marker: every step at or before its clock.
    markers.sort()
    counts = [{oid: 0 for oid in oid_stepper} for _ in markers]
    for oid, first, interval, add, count, sign in steps_log:
        last = first + (count - 1) * interval + add * (count - 1) * count // 2
        for i, clock in enumerate(markers):
            if last <= clock:
                counts[i][oid] += sign * count
            elif first <= clock:
                t, step_interval, n = first, interval, 0
                while n < count and t <= clock:
                    n += 1
                    step_interval += add
                    t += step_interval
                counts[i][oid] += sign * n
    last_step = max(c for c in last_clock.values())

    # The first marker is the reference: just after G28.
    ref = counts[0]
    result = dict(extra)
    result["clock_freq"] = CLOCK_FREQ
    result["steppers"] = {s["name"]: s["steps_per_unit"] for s in oid_stepper.values()}
    result["markers"] = []
    for i, clock in enumerate(markers):
        entry = {"time_s": (clock - markers[0]) / CLOCK_FREQ, "steps": {}}
        for oid, s in oid_stepper.items():
            home = round(s["position_endstop"] * s["steps_per_unit"])
            entry["steps"][s["name"]] = home + counts[i][oid] - ref[oid]
        result["markers"].append(entry)
    result["last_step_time_s"] = (last_step - markers[0]) / CLOCK_FREQ
    with open(out_path, "w") as out:
        json.dump(result, out, indent=1, sort_keys=True)
        out.write("\n")


if __name__ == "__main__":
    main()
