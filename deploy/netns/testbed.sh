#!/usr/bin/env bash
# Network-namespace test bed: every agent and the monitor on its own virtual host (Linux network
# namespace), each linked to a router host by a veth pair. Nothing leaves the namespaces this script
# creates: the addresses (10.250.K.0/30) exist only inside them. Needs root and iproute2.
#
#   testbed.sh up K [PREFIX]        create PREFIX-r (router), PREFIX-m (monitor), PREFIX-0..K-1 (agents)
#   testbed.sh down [PREFIX]        delete them (idempotent)
#   testbed.sh addr NAME [PREFIX]   print the router's address on NAME's link (what NAME connects to)
#   testbed.sh run K OUT [PREFIX] -- [mission args]
#                                   up, a router on every link address, the monitor and K agents each in
#                                   its namespace (client mode), wait for the monitor, down; writes OUT/
#   testbed.sh team K OUT [PREFIX]  up, a router, and K agents from a mission file (OUT/mission.json), no
#                                   monitor at all: the team starts, stops and leaves by itself; then
#                                   `uavsearch collect OUT` (env PANEL, SEED, PROFILE, SPEED); down
#
# Link k (agents k = 0..K-1, monitor k = K): router side 10.250.k.1/30, host side 10.250.k.2/30.
# The router listens on each of its link addresses explicitly (never on 0.0.0.0 / [::]).
set -euo pipefail

PY="${PYTHON:-python3}"
PORT="${TESTBED_PORT:-7447}"

die() { echo "testbed: $*" >&2; exit 2; }
need_root() { [ "$(id -u)" = 0 ] || die "must run as root (network namespaces)"; command -v ip >/dev/null || die "iproute2 'ip' not found"; }

ns_names() { # K PREFIX -> names of host namespaces (agents then monitor)
  local k=$1 p=$2 i
  for ((i = 0; i < k; i++)); do echo "$p-$i"; done
  echo "$p-m"
}

up() {
  local k=$1 p=${2:-uavtb} i=0 name
  need_root
  ip netns add "$p-r"
  ip -n "$p-r" link set lo up
  ip netns exec "$p-r" sysctl -qw net.ipv4.ip_forward=0
  for name in $(ns_names "$k" "$p"); do
    ip netns add "$name"
    ip -n "$name" link set lo up
    ip link add "v$p$i" type veth peer name "w$p$i"
    ip link set "v$p$i" netns "$p-r"
    ip link set "w$p$i" netns "$name"
    ip -n "$p-r" addr add "10.250.$i.1/30" dev "v$p$i"
    ip -n "$name" addr add "10.250.$i.2/30" dev "w$p$i"
    ip -n "$p-r" link set "v$p$i" up
    ip -n "$name" link set "w$p$i" up
    i=$((i + 1))
  done
  echo "testbed $p: router $p-r, hosts $(ns_names "$k" "$p" | tr '\n' ' ')" >&2
}

down() {
  local p=${1:-uavtb} ns
  for ns in $(ip netns list 2>/dev/null | awk '{print $1}' | grep -E "^$p-" || true); do
    # end only the processes this test bed started inside its namespaces
    for pid in $(ip netns pids "$ns" 2>/dev/null || true); do kill -TERM "$pid" 2>/dev/null || true; done
  done
  sleep 0.5
  for ns in $(ip netns list 2>/dev/null | awk '{print $1}' | grep -E "^$p-" || true); do
    for pid in $(ip netns pids "$ns" 2>/dev/null || true); do kill -KILL "$pid" 2>/dev/null || true; done
    ip netns del "$ns" 2>/dev/null || true
  done
}

link_index() { # NAME K -> link index
  local name=$1 k=$2
  case "$name" in *-m) echo "$k" ;; *) echo "${name##*-}" ;; esac
}

run() {
  local k=$1 out=$2 p=${3:-uavtb}
  shift 3 || true
  [ "${1:-}" = "--" ] && shift
  need_root
  mkdir -p "$out"
  down "$p"
  TB_PREFIX=$p
  trap 'down "$TB_PREFIX"' EXIT
  trap 'exit 130' INT TERM
  up "$k" "$p"
  local i
  start_router "$k" "$out" "$p"
  local router=$ROUTER
  local scene="$out/scene.json"
  "$PY" -c "from uavsearch.sim.scenes import generate_scene; generate_scene('${PANEL:-A}', ${SEED:-3}).save('$scene')"
  local common=(--scene "$scene" --mode client --mission-id "$p" "$@")
  ip netns exec "$p-m" "$PY" -m uavsearch.agents monitor --agents "$k" --out "$out" --json "$out/metrics.json" \
    --connect "tcp/10.250.$k.1:$PORT" "${common[@]}" >"$out/monitor.log" 2>&1 &
  local mon=$!
  local agents=()
  for ((i = 0; i < k; i++)); do
    ip netns exec "$p-$i" "$PY" -m uavsearch.agents agent --uav "$i" --connect "tcp/10.250.$i.1:$PORT" "${common[@]}" \
      >"$out/agent$i.log" 2>&1 &
    agents+=($!)
  done
  local rc=0
  wait "$mon" || rc=$?
  for pid in "${agents[@]}"; do wait "$pid" || true; done
  kill -TERM "$router" 2>/dev/null || true
  wait "$router" || true
  echo "testbed: monitor exited with $rc; results in $out" >&2
  return "$rc"
}

start_router() { # K OUT PREFIX: a router on every link address, once it accepts on the monitor's link (bounded)
  local k=$1 out=$2 p=$3 listen=() i tries=0
  for ((i = 0; i <= k; i++)); do listen+=(--listen "tcp/10.250.$i.1:$PORT"); done
  ip netns exec "$p-r" "$PY" -m uavsearch.agents router "${listen[@]}" >"$out/router.log" 2>&1 &
  ROUTER=$!
  until ip netns exec "$p-m" "$PY" -c "import socket,sys; socket.create_connection(('10.250.$k.1', $PORT), 0.5)" 2>/dev/null; do
    tries=$((tries + 1)); [ $tries -gt 100 ] && die "router did not come up"; sleep 0.1
  done
}

team() {
  local k=$1 out=$2 p=${3:-uavtb} i rc=0 agents=()
  need_root
  mkdir -p "$out"
  down "$p"
  TB_PREFIX=$p
  trap 'down "$TB_PREFIX"' EXIT
  trap 'exit 130' INT TERM
  up "$k" "$p"
  start_router "$k" "$out" "$p"
  "$PY" - "$out" "$p" <<PYEOF
import sys
from pathlib import Path
from uavsearch.agents.mission_file import MissionFile, write_mission_file
from uavsearch.sim.scenes import generate_scene
out = Path(sys.argv[1])
generate_scene("${PANEL:-A}", ${SEED:-3}).save(out / "scene.json")
mf = MissionFile(mission=sys.argv[2], scene="scene.json", profile="${PROFILE:-ideal}", speed=${SPEED:-50},
                 params={"protocol": "robust", "termination": "local"})
write_mission_file(out / "mission.json", mf)
PYEOF
  for ((i = 0; i < k; i++)); do
    ip netns exec "$p-$i" "$PY" -m uavsearch.agents agent --mission "$out/mission.json" --uav "$i" --mode client \
      --connect "tcp/10.250.$i.1:$PORT" >"$out/agent$i.log" 2>&1 &
    agents+=($!)
  done
  for pid in "${agents[@]}"; do wait "$pid" || rc=$?; done
  kill -TERM "$ROUTER" 2>/dev/null || true
  wait "$ROUTER" || true
  echo "testbed: the team ended (last agent exit code $rc); collecting $out" >&2
  [ "$rc" = 0 ] || return "$rc"
  "$PY" -m uavsearch.agents collect "$out" --json "$out/metrics.json" >"$out/collect.log" 2>&1
}

cmd=${1:-}
shift || true
case "$cmd" in
  up) [ $# -ge 1 ] || die "usage: $0 up K [PREFIX]"; up "$@" ;;
  down) down "$@" ;;
  addr) i=$(link_index "$1" "${3:-4}"); echo "tcp/10.250.$i.1:$PORT" ;;
  run) [ $# -ge 2 ] || die "usage: $0 run K OUT [PREFIX] -- [agent/monitor args]"; run "$@" ;;
  team) [ $# -ge 2 ] || die "usage: $0 team K OUT [PREFIX]"; team "$@" ;;
  *) sed -n '2,19p' "$0"; exit 2 ;;
esac
