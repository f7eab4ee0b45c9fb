#!/usr/bin/env bash
# End-to-end check of the secure deployment (docker-compose.secure.yml): makes a fresh authority and certificates
# for every role in a temporary folder, starts router, plant, monitor and prognostics with TLS and the access
# control, and checks from the tools containers, each with its own role's certificate:
#   1. complete health reports from every unit reach an operator (shipped estimator, no training);
#   2. an operator's fault injection lands and the prognostics node reports it;
#   3. a viewer reads the history, but its fault command and maintenance record go nowhere: the unit's fault
#      state is unchanged and no maintenance is recorded;
#   4. a client with a certificate of another authority opens no session;
# then removes the containers, the volumes and the certificates. Prints each step's elapsed time; exits non-zero on
# the first failure.
#
#   deploy/smoke-secure.sh [--no-build]
set -euo pipefail
cd "$(dirname "$0")"
project="${EHA_SMOKE_PROJECT:-ehasecure}"
export EHA_ESTIMATOR_ARGS=""
export EHA_PORT="${EHA_PORT:-17448}"
export EHA_DASHBOARD_PORT="${EHA_DASHBOARD_PORT:-18082}"
certs=$(mktemp -d "${TMPDIR:-/tmp}/eha-certs.XXXXXX")
other=$(mktemp -d "${TMPDIR:-/tmp}/eha-other.XXXXXX")
export EHA_CERTS="$certs"
dc() { docker-compose -p "$project" -f docker-compose.secure.yml "$@"; }
as() { local role=$1; shift; dc run --rm -T "$role" "$@"; }
t0=$(date +%s)
step() { echo "[$(($(date +%s) - t0)) s] $*"; }
cleanup() { dc down -v >/dev/null 2>&1 || true; rm -rf "$certs" "$other"; }
fail() { echo "smoke-secure: FAIL: $*" >&2; dc logs --no-color --tail 40 >&2 || true; cleanup; exit 1; }
trap cleanup EXIT
json() { python3 -c "import json,sys; r=[json.loads(l) for l in sys.stdin if l.strip()]; $1"; }

[ "${1:-}" = "--no-build" ] || ./build-image.sh
bash secure/make-certs.sh "$certs" >/dev/null
bash secure/make-certs.sh "$other" operator >/dev/null
step "certificates made"
dc down -v >/dev/null 2>&1 || true
dc up -d
step "router and nodes started (TLS, access control)"

# 1. Complete reports from every unit reach an operator.
reports=$(timeout 120 docker-compose -p "$project" -f docker-compose.secure.yml run --rm -T operator watch --json \
  --count 16 2>/dev/null) || fail "no health reports within 2 min"
units=$(echo "$reports" | json 'print(" ".join(sorted({x["unit"] for x in r if x["complete"]})))')
[ "$units" = "u1 u2 u3 u4" ] || fail "complete reports from units [$units], expected u1 u2 u3 u4"
step "an operator receives complete health reports from $units"

# 2. An operator's injection lands and is reported.
as operator inject --unit u1 --fault spool_friction=0.6 >/dev/null || fail "the operator's injection was refused"
seen=""
for _ in $(seq 1 30); do
  seen=$(as operator watch --json --count 4 | json '
u = [x for x in r if x["unit"] == "u1" and x["complete"]]
print(" ".join("%.2f:%s" % (x["faults"]["spool_friction"]["level"], x["alerts"]["spool_friction"]) for x in u))')
  if echo "$seen" | grep -Eq '(0\.[4-9][0-9]|1\.00):(caution|warning)'; then break; fi
  seen=""
done
[ -n "$seen" ] || fail "u1's spool friction 0.6 never reported at caution or warning"
step "operator injected spool_friction=0.6 into u1: estimate:alert $seen"

# The dashboard (viewer's certificate) lists every unit, u1 on top, and draws u1's history.
top=$(python3 dashboard-top.py "$EHA_DASHBOARD_PORT" u1 4) || fail "the dashboard (viewer) does not list the four units with u1 on top"
points=$(python3 -c "
import json, urllib.request
u = json.load(urllib.request.urlopen('http://127.0.0.1:$EHA_DASHBOARD_PORT/api/unit/u1', timeout=30))
print(sum(len(f['points']) for f in u['faults']), 'estimates, alerts list', 'not answered (viewer)' if u['alerts_error'] else 'answered')") \
  || fail "the dashboard's unit page"
step "dashboard as viewer: $top; u1's page: $points"

# 3. A viewer reads the history; its fault command and maintenance record go nowhere.
as viewer history --unit u2 --last 1 >/dev/null || fail "a viewer cannot read u2's history"
before=$(as operator inject --unit u2) || fail "the operator cannot read u2's fault state"
if as viewer inject --unit u2 --fault torque_motor=0.9 >/dev/null 2>&1; then fail "a viewer's injection was answered"; fi
after=$(as operator inject --unit u2) || fail "the operator cannot read u2's fault state"
# The levels grow by themselves every cycle (the fleet's growth rates); the viewer asked for torque_motor at 0.9.
grown=$(python3 -c "import json,sys; b,a=(json.loads(x) for x in sys.argv[1:]); \
print('same' if a['growth']==b['growth'] and a['levels']['torque_motor'] < 0.5 else 'changed')" "$before" "$after")
[ "$grown" = same ] || fail "u2's fault state changed after a viewer's injection: $before -> $after"
if as viewer maintenance --unit u2 --action replace >/dev/null 2>&1; then fail "a viewer's maintenance was answered"; fi
records=$(as operator maintenance --unit u2) || fail "the operator cannot list u2's maintenance"
grep -qi "replace" <<<"$records" && fail "a viewer's maintenance was recorded: $records"
step "a viewer reads the history; its injection and maintenance were refused, u2 unchanged"

# 4. A certificate of another authority opens no session.
if docker-compose -p "$project" -f docker-compose.secure.yml run --rm -T \
  -v "$other/operator.pem:/certs/operator.pem:ro" -v "$other/operator.key:/certs/operator.key:ro" \
  operator status >/dev/null 2>&1; then
  fail "a client with another authority's certificate was served"
fi
step "a certificate of another authority opens no session"
echo "smoke-secure: OK"
