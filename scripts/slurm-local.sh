#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for `imas2 plan --executor slurm`'s tests and for trying it out.
#
#   bash scripts/slurm-local.sh start    install (Debian's slurm-wlm and munge) if missing, configure, start
#   bash scripts/slurm-local.sh stop     stop the daemons
#   bash scripts/slurm-local.sh status   whether the node answers
#
# Idempotent: `start` with the cluster up does nothing; `stop` with it down does nothing. Needs root (or sudo)
# for the install and the daemons; no systemd. One partition, `debug`, with every CPU of this machine.
set -euo pipefail

sudo=""
[ "$(id -u)" = 0 ] || sudo="sudo"
conf=/etc/slurm/slurm.conf
node=$(hostname -s)

answers() {
  command -v sinfo >/dev/null && timeout 5 sinfo -h -n "$node" -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated|completing)'
}

start() {
  if answers; then
    echo "slurm-local: the node $node answers"
    return
  fi
  if ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends slurm-wlm munge
  fi
  # munge: the package makes a key; the daemon runs as its own user.
  if [ ! -s /etc/munge/munge.key ]; then
    $sudo /usr/sbin/mungekey --create --force 2>/dev/null || $sudo dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    $sudo chown munge:munge /etc/munge/munge.key
    $sudo chmod 400 /etc/munge/munge.key
  fi
  # The daemons find each other by this machine's short name.
  getent hosts "$node" >/dev/null || echo "127.0.0.1 $node" | $sudo tee -a /etc/hosts >/dev/null
  $sudo mkdir -p /run/munge /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
  $sudo chown munge:munge /run/munge
  if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    $sudo runuser -u munge -- /usr/sbin/munged
    for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
  fi
  munge -n | unmunge >/dev/null || { echo "slurm-local: munge does not authenticate" >&2; exit 1; }
  local memory
  memory=$(awk '/MemTotal/ { print int($2 / 1024 * 0.8) }' /proc/meminfo)
  $sudo tee "$conf" >/dev/null <<EOF
# Written by scripts/slurm-local.sh: a one-node cluster for tests.
ClusterName=local
SlurmctldHost=$node
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ReturnToService=2
MinJobAge=3600
# Start a batch job as soon as a slot frees (the default waits up to 3 s to batch launches).
SchedulerParameters=sched_min_interval=100000,batch_sched_delay=0
NodeName=$node CPUs=$(nproc) RealMemory=$memory State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
  pgrep -x slurmctld >/dev/null || $sudo /usr/sbin/slurmctld
  pgrep -x slurmd >/dev/null || $sudo /usr/sbin/slurmd
  for _ in $(seq 100); do
    if answers; then
      echo "slurm-local: the node $node answers"
      return
    fi
    sleep 0.2
  done
  # A node left down by an earlier run comes back on request.
  $sudo scontrol update nodename="$node" state=resume 2>/dev/null || true
  for _ in $(seq 50); do
    answers && { echo "slurm-local: the node $node answers"; return; }
    sleep 0.2
  done
  echo "slurm-local: the node $node does not answer; see /var/log/slurm/slurmctld.log and slurmd.log" >&2
  exit 1
}

stop() {
  for daemon in slurmd slurmctld; do
    if [ -s "/run/$daemon.pid" ]; then
      $sudo kill "$(cat "/run/$daemon.pid")" 2>/dev/null || true
    fi
    $sudo pkill -x "$daemon" 2>/dev/null || true
  done
  echo "slurm-local: stopped"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) if answers; then echo "slurm-local: the node $node answers"; else echo "slurm-local: down"; exit 1; fi ;;
  *) echo "usage: bash scripts/slurm-local.sh start|stop|status" >&2; exit 2 ;;
esac
