#!/usr/bin/env python3
"""Fault-injection suite of the docker-compose deployment (deploy/docker-compose.yml).

Starts the deployment from the image deploy/build-image.sh built, waits until every container is healthy and every
unit reported, then throws five failures at it, one after the other, each step asserting what an operator sees and
that nothing stored is lost, and measuring its recovery time:

1. kill -9 the plant: Docker restarts it; the units resume at their cycle counts and fault levels, their trends go
   on (same life, same baseline, no cycle regression reported);
2. stop the monitor for four flight cycles: those checks are reported incomplete naming the monitor, the units go
   `stale`, and recover (`fresh`, complete) once it is back;
3. disconnect the active prognostics container from the network for a minute: its history records the units
   `unreachable` meanwhile (the gap explained), nothing is duplicated, and checks resume after the reconnection;
4. kill -9 the active prognostics node: the standby takes over (time measured), every report a subscriber saw is
   in the history, check ids continue without repeating;
5. restart the router: every node reconnects by itself (no container restarted), all units report again.

Operator commands run from the host with the build's `eha` binary against the router's port published on loopback
(`eha ... -e tcp/127.0.0.1:$EHA_PORT`), as deploy/README.md shows. A subscriber (`eha watch --json`) runs through the
whole suite; at the end, every report it saw must be in the history, unchanged, and no unit's history may hold a
check id twice. Prints each step's recovery time and a summary table; exits non-zero on the first failure.

    deploy/faults.py [--no-build] [--profile dev|release]
"""

import argparse
import json
import os
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PROJECT = os.environ.get("EHA_FAULTS_PROJECT", "ehafaults")
PORT = os.environ.get("EHA_PORT", "17448")
DASHBOARD_PORT = os.environ.get("EHA_DASHBOARD_PORT", "18081")
UNITS = ["u1", "u2", "u3", "u4"]
CYCLE_S = 5.0  # deploy/fleet.toml's cycle_period_s
T0 = time.monotonic()


def log(msg):
    print(f"[{time.monotonic() - T0:6.1f} s] {msg}", flush=True)


class Failed(Exception):
    pass


def dc(*args, check=True, capture=True):
    cmd = ["docker-compose", "-p", PROJECT, "-f", os.path.join(HERE, "docker-compose.yml"), *args]
    r = subprocess.run(cmd, capture_output=capture, text=True, env={**os.environ, "EHA_PORT": PORT, "EHA_DASHBOARD_PORT": DASHBOARD_PORT})
    if check and r.returncode != 0:
        raise Failed(f"{' '.join(cmd)}: {r.stderr.strip()[-2000:]}")
    return r.stdout if capture else ""


def docker(*args, check=True):
    r = subprocess.run(["docker", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise Failed(f"docker {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


EHA = None


def eha(*args, timeout=60):
    cmd = [EHA, *args, "-e", f"tcp/127.0.0.1:{PORT}", "--mode", "client", "--no-multicast-scouting"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def history(unit):
    code, out, err = eha("history", "--unit", unit, "--format", "json")
    if code != 0:
        raise Failed(f"history of {unit}: {err.strip()}")
    return json.loads(out)


def fleet_status():
    """The fleet status (`<prefix>/status`), or None when no prognostics node answers."""
    code, out, _ = eha("status", "--json", timeout=30)
    for line in out.splitlines():
        try:
            v = json.loads(line)
        except ValueError:
            continue
        if "units" in v and "nodes" in v:
            return v
    return None


def fault_state(unit):
    code, out, err = eha("inject", "--unit", unit, timeout=40)
    if code != 0:
        raise Failed(f"fault state of {unit}: {err.strip()}")
    return json.loads(out)


def container(service, index=1):
    return docker("ps", "-q", "--filter", f"label=com.docker.compose.project={PROJECT}",
                  "--filter", f"label=com.docker.compose.service={service}")


def pid(cid):
    return int(docker("inspect", "-f", "{{.State.Pid}}", cid))


def restarts(cid):
    return int(docker("inspect", "-f", "{{.RestartCount}}", cid))


def health_of(cid):
    return docker("inspect", "-f", "{{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}", cid)


def wait(what, pred, limit_s, every_s=1.0):
    """Polls `pred` until it returns a true value (returned), for at most `limit_s` seconds."""
    start = time.monotonic()
    last_err = None
    while time.monotonic() - start < limit_s:
        try:
            v = pred()
            if v:
                return v
        except (Failed, subprocess.TimeoutExpired, ValueError, KeyError) as e:
            last_err = e
        time.sleep(every_s)
    raise Failed(f"{what}: not within {limit_s:.0f} s" + (f" (last error: {last_err})" if last_err else ""))


def active_prognostics():
    """The container id of the prognostics node that holds the store's lock (its holder line names its host, the
    container's short id), and the other one (the standby)."""
    ids = [container("prognostics"), container("prognostics-standby")]
    for cid in ids:
        r = subprocess.run(["docker", "cp", f"{cid}:/data/health.lock", "-"], capture_output=True)
        if r.returncode != 0:
            continue
        # `docker cp ... -` writes a tar stream: the file's content follows its 512-byte header.
        holder = r.stdout[512:].split(b"\0")[0].decode(errors="replace")
        for c in ids:
            if f"host {c[:12]}" in holder:
                return c, [x for x in ids if x != c][0], holder
    raise Failed("no prognostics container holds the store's lock")


class Watcher:
    """`eha watch --json` in the background: every report a subscriber saw, by (unit, check)."""

    def __init__(self):
        self.seen = {}
        self.proc = subprocess.Popen(
            [EHA, "watch", "--json", "-e", f"tcp/127.0.0.1:{PORT}", "--mode", "client", "--no-multicast-scouting"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            with self.lock:
                self.seen[(r["unit"], r["check"])] = r

    def reports(self):
        with self.lock:
            return dict(self.seen)

    def stop(self):
        self.proc.kill()


def complete_after(unit, t_wall, check_above=0):
    """u's first complete report stored after wall-clock time `t_wall` (RFC 3339 string compare) with a check id
    above `check_above`, or None."""
    for r in history(unit):
        if r["complete"] and r["time"] > t_wall and r["check"] > check_above:
            return r
    return None


def now_rfc3339():
    """Now, as the nodes stamp their reports (RFC 3339 UTC, milliseconds): compared as text with their `time`."""
    t = time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + ".%03dZ" % int((t % 1.0) * 1000)


def last_check(unit):
    h = history(unit)
    return max((r["check"] for r in h), default=0)


def no_duplicates():
    for u in UNITS:
        checks = [r["check"] for r in history(u)]
        if len(checks) != len(set(checks)):
            raise Failed(f"{u}'s history holds a check id twice")
        if checks != sorted(checks):
            raise Failed(f"{u}'s history is not in check order")


def step1_kill_plant():
    before = {u: fault_state(u) for u in UNITS}
    life = {u: [r for r in history(u) if r["complete"]][-1] for u in UNITS}
    cid = container("plant")
    n0 = restarts(cid)
    t_wall = now_rfc3339()
    subprocess.run(["kill", "-9", str(pid(cid))], check=False)
    t = time.monotonic()
    log(f"plant killed (cycles before: {', '.join(u + ' ' + str(before[u]['cycle']) for u in UNITS)})")
    wait("the plant restarted by Docker", lambda: restarts(cid) > n0, 60)
    after = wait("the plant answers again", lambda: {u: fault_state(u) for u in UNITS}, 60)
    for u in UNITS:
        if after[u]["cycle"] < before[u]["cycle"]:
            raise Failed(f"{u} came back at cycle {after[u]['cycle']}, below {before[u]['cycle']}")
        for f, v in before[u]["levels"].items():
            if after[u]["levels"][f] + 1e-12 < v:
                raise Failed(f"{u}'s {f} came back at {after[u]['levels'][f]}, below {v}")
    reports = wait("a complete report of every unit after the restart",
                   lambda: (lambda rs: rs if all(rs.values()) else None)({u: complete_after(u, t_wall) for u in UNITS}),
                   120, 2)
    recovery = time.monotonic() - t
    for u in UNITS:
        r, l = reports[u], life[u]
        if r["life"] != l["life"] or r.get("baseline_check") != l.get("baseline_check"):
            raise Failed(f"{u} started a new life or baseline after the plant restart: {r} vs {l}")
        regressed = [x for x in history(u) if x["time"] > t_wall and "below the unit's last checked cycle" in
                     (x.get("reason") or "")]
        if regressed:
            raise Failed(f"{u}: a cycle regression was reported after the restart: {regressed[0]['reason']}")
    log(f"plant back: units resumed at cycles {', '.join(u + ' ' + str(after[u]['cycle']) for u in UNITS)}, same lives "
        f"and baselines, every unit complete again {recovery:.1f} s after the kill")
    return recovery


def step2_stop_monitor():
    t_wall = now_rfc3339()
    last = {u: last_check(u) for u in UNITS}
    dc("stop", "monitor")
    log("monitor stopped")
    time.sleep(4 * CYCLE_S + 7)
    stale = wait("u1 reported stale with the monitor missing", lambda: [
        r for r in history("u1") if r["time"] > t_wall and not r["complete"] and r.get("status") == "stale"
        and "monitor" in r.get("missing", [])], 30, 2)
    incomplete = [r for r in history("u1") if r["time"] > t_wall and not r["complete"]]
    if not all("monitor" in (r.get("reason") or "") for r in incomplete):
        raise Failed(f"an incomplete check does not name the monitor: {incomplete}")
    fs = fleet_status()
    if not fs or fs["units"]["u1"]["status"] != "stale" or fs["nodes"].get("monitor") != "lost":
        raise Failed(f"the fleet status does not say u1 stale and the monitor lost: {fs}")
    if stale[0].get("since") is None:
        raise Failed(f"a stale report does not say since when: {stale[0]}")
    log(f"u1: {len(incomplete)} incomplete checks naming the monitor, stale since {stale[0]['since']}; fleet status: "
        f"monitor {fs['nodes']['monitor']}")
    t_start = now_rfc3339()
    dc("start", "monitor")
    t = time.monotonic()
    wait("every unit complete and fresh again",
         lambda: all(complete_after(u, t_start, last[u]) for u in UNITS)
         and (lambda f: f and all(f["units"][u]["status"] == "fresh" for u in UNITS))(fleet_status()), 120, 2)
    recovery = time.monotonic() - t
    log(f"monitor back: every unit complete and fresh {recovery:.1f} s after its start")
    return recovery


def step3_partition():
    active, _, _ = active_prognostics()
    network = f"{PROJECT}_default"
    t_wall = now_rfc3339()
    last = {u: last_check(u) for u in UNITS}
    docker("network", "disconnect", network, active)
    log(f"active prognostics {active[:12]} disconnected from {network}")
    time.sleep(20)
    if fleet_status() is not None:
        # The standby must not have taken over: the active node still holds the lock.
        raise Failed("a prognostics node answers the fleet status while the active one is cut off")
    log("meanwhile: no prognostics node answers on the bus (the operator's `eha status` says so)")
    time.sleep(40)
    docker("network", "connect", network, active)
    t = time.monotonic()
    t_back = now_rfc3339()
    log("reconnected")
    wait("every unit complete again", lambda: all(complete_after(u, t_back, last[u]) for u in UNITS), 120, 2)
    recovery = time.monotonic() - t
    for u in UNITS:
        gap = [r for r in history(u) if t_wall < r["time"] < t_back]
        if not any(r.get("status") == "unreachable" for r in gap):
            raise Failed(f"{u}'s history does not explain the partition: {[(r['check'], r.get('status'), r.get('reason')) for r in gap]}")
    no_duplicates()
    log(f"partition: every unit's history says unreachable during it, no check id twice; complete again "
        f"{recovery:.1f} s after the reconnection")
    return recovery


def step4_kill_active(watcher):
    active, standby, holder = active_prognostics()
    seen_before = watcher.reports()
    last = {u: last_check(u) for u in UNITS}
    t_wall = now_rfc3339()
    subprocess.run(["kill", "-9", str(pid(active))], check=False)
    t = time.monotonic()
    log(f"active prognostics killed ({holder})")
    new_active = wait("a prognostics node holds the lock again", lambda: active_prognostics()[0], 60, 0.25)
    wait("the fleet status answered again", fleet_status, 60, 0.5)
    takeover = time.monotonic() - t
    wait("every unit complete again", lambda: all(complete_after(u, t_wall, last[u]) for u in UNITS), 120, 1)
    recovery = time.monotonic() - t
    for (u, c), r in seen_before.items():
        stored = [x for x in history(u) if x["check"] == c]
        if not stored or stored[0] != r:
            raise Failed(f"report {u}/{c} a subscriber saw is not in the history as seen")
    for u in UNITS:
        after = [r["check"] for r in history(u) if r["time"] > t_wall]
        if after and min(after) <= last[u]:
            raise Failed(f"{u}: check id {min(after)} after the takeover repeats one before ({last[u]})")
    no_duplicates()
    who = "the standby" if new_active == standby else "the restarted container"
    log(f"{who} took over in {takeover:.1f} s (fleet status answered); every unit complete {recovery:.1f} s after "
        f"the kill; the {len(seen_before)} reports seen before are all in the history, check ids continue")
    return takeover, recovery


def step5_restart_router():
    counts = {s: restarts(container(s)) for s in ["plant", "monitor", "prognostics", "prognostics-standby"]}
    last = {u: last_check(u) for u in UNITS}
    dc("restart", "router")
    t = time.monotonic()
    t_wall = now_rfc3339()
    log("router restarted")
    wait("every unit complete again", lambda: all(complete_after(u, t_wall, last[u]) for u in UNITS), 180, 2)
    recovery = time.monotonic() - t
    now = {s: restarts(container(s)) for s in counts}
    if now != counts:
        raise Failed(f"containers were restarted instead of reconnecting: {counts} -> {now}")
    log(f"every node reconnected by itself (no container restarted); every unit complete {recovery:.1f} s after "
        f"the router's restart")
    return recovery


def main():
    global EHA
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--profile", default=os.environ.get("EHA_PROFILE", "release"), choices=["dev", "release"])
    a = ap.parse_args()
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    EHA = os.path.join(target, "debug" if a.profile == "dev" else "release", "eha")
    if not a.no_build:
        subprocess.run([os.path.join(HERE, "build-image.sh"), "--profile", a.profile], check=True)
    dc("down", "-v", check=False)
    watcher = None
    results = []
    try:
        dc("up", "-d")
        log("deployment started")
        services = ["router", "plant", "monitor", "prognostics", "prognostics-standby"]
        wait("every container healthy", lambda: all(health_of(container(s)) == "healthy" for s in services), 180, 2)
        log("every container healthy")
        watcher = Watcher()
        wait("a complete report of every unit", lambda: all(any(r["complete"] for r in history(u)) for u in UNITS),
             180, 2)
        log("every unit reported")
        # A few flight cycles flown, so that a plant coming back new (at cycle 0) would show.
        wait("every unit past cycle 4", lambda: all(fault_state(u)["cycle"] >= 4 for u in UNITS), 120, 2)
        results.append(("1. kill -9 the plant", "every unit complete again", step1_kill_plant()))
        results.append(("2. stop the monitor (4 cycles)", "every unit complete and fresh again", step2_stop_monitor()))
        results.append(("3. partition the active prognostics (60 s)", "every unit complete again", step3_partition()))
        takeover, recovery = step4_kill_active(watcher)
        results.append(("4. kill -9 the active prognostics", "standby answers the fleet status", takeover))
        results.append(("", "every unit complete again", recovery))
        results.append(("5. restart the router", "every unit complete again", step5_restart_router()))
        seen = watcher.reports()
        for (u, c), r in seen.items():
            stored = [x for x in history(u) if x["check"] == c]
            if not stored or stored[0] != r:
                raise Failed(f"report {u}/{c} a subscriber saw is not in the history as seen")
        no_duplicates()
        log(f"all {len(seen)} reports the subscriber saw are in the history; no check id twice")
    except Failed as e:
        print(f"faults: FAILED: {e}", file=sys.stderr)
        print(dc("logs", "--tail", "40", check=False), file=sys.stderr)
        return 1
    finally:
        if watcher:
            watcher.stop()
        dc("down", "-v", check=False)
    print("\n| step | recovered when | seconds |\n|---|---|---:|")
    for step, what, s in results:
        print(f"| {step} | {what} | {s:.1f} |")
    print("faults: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
