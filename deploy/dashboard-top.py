#!/usr/bin/env python3
"""Waits until the dashboard on the host's loopback lists UNITS units with UNIT on top at caution or warning, and
prints its fleet table as `unit:alert` words in the dashboard's order (by urgency). Shared by deploy/smoke.sh and
deploy/smoke-secure.sh.

    dashboard-top.py PORT UNIT UNITS [--tries N]      (every 2 s, 30 tries by default; exit 1 if never)
"""
import argparse
import json
import sys
import time
import urllib.request


def table(port):
    url = f"http://127.0.0.1:{port}/api/fleet"
    with urllib.request.urlopen(url, timeout=5) as r:
        fleet = json.load(r)
    return [f"{row['unit']}:{row['alert']}" for row in fleet["units"]]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("port", type=int)
    p.add_argument("unit")
    p.add_argument("units", type=int)
    p.add_argument("--tries", type=int, default=30)
    a = p.parse_args()
    last = "(no answer)"
    for _ in range(a.tries):
        try:
            rows = table(a.port)
            last = " ".join(rows) or "(empty)"
            if len(rows) == a.units and rows[0] in (f"{a.unit}:caution", f"{a.unit}:warning"):
                print(last)
                return 0
        except (OSError, ValueError, KeyError) as e:
            last = f"({e})"
        time.sleep(2)
    print(f"last table: {last}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
