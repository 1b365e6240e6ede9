#!/usr/bin/env bash
# Installs and starts a single-node Slurm cluster on localhost from Debian's packages (munge, slurmctld,
# slurmd): the machine is its own controller and its only compute node, with one partition `demdeck`
# holding all its cores. For demdeck's Slurm tests and CI; not a production set-up.
#
# Runs as root (apt-get, daemons). Idempotent: packages already installed are not reinstalled, a
# running cluster whose configuration is unchanged is left alone, and concurrent callers (pytest-xdist
# workers) are serialised by a lock. Works without systemd (containers, VMs started without it): the
# daemons are started directly. No cgroups are needed (proctrack/linuxproc, task/none).
#
# Exit status: 0 = cluster up (a node answers `sinfo` as idle or mixed and `srun true` runs);
# 3 = cannot install or start here (not root, no apt-get, a daemon refuses to start): the reason is the
# last line on stderr. Logs: /var/log/slurm/slurmctld.log, slurmd.log, /var/log/munge/munged.log.
set -euo pipefail

say() { echo "slurm_up: $*" >&2; }
die() { say "$*"; exit 3; }

[ "$(id -u)" -eq 0 ] || die "needs root to install and start Slurm (run it as root, or with sudo)"

mkdir -p /run/lock
exec 9>/run/lock/demdeck-slurm-up.lock
flock -w 600 9 || die "another slurm_up.sh has held the lock for 10 minutes"

# ---------------------------------------------------------------- packages
need=()
for pkg in munge slurmctld slurmd slurm-client; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  command -v apt-get >/dev/null || die "apt-get is not available to install ${need[*]}"
  say "installing ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # no daemon starts from the packages' maintainer scripts (this script starts them below); an
  # existing policy-rc.d (container images ship one) is left as it is
  made_policy=0
  if [ ! -e /usr/sbin/policy-rc.d ]; then
    printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod +x /usr/sbin/policy-rc.d
    made_policy=1
    trap 'rm -f /usr/sbin/policy-rc.d' EXIT
  fi
  if ! apt-get install -y -q --no-install-recommends "${need[@]}" >/tmp/slurm_up.apt.log 2>&1; then
    apt-get update -q >>/tmp/slurm_up.apt.log 2>&1 || true
    apt-get install -y -q --no-install-recommends "${need[@]}" >>/tmp/slurm_up.apt.log 2>&1 ||
      die "apt-get install ${need[*]} failed (see /tmp/slurm_up.apt.log)"
  fi
  if [ $made_policy -eq 1 ]; then rm -f /usr/sbin/policy-rc.d; trap - EXIT; fi
fi
for exe in munged slurmctld slurmd; do
  command -v "$exe" >/dev/null || [ -x "/usr/sbin/$exe" ] || die "$exe is missing after installation"
done

# ---------------------------------------------------------------- munge
if [ ! -s /etc/munge/munge.key ]; then
  say "creating /etc/munge/munge.key"
  if command -v mungekey >/dev/null; then mungekey --create --force >/dev/null
  else dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none; fi
fi
chown munge:munge /etc/munge /etc/munge/munge.key
chmod 700 /etc/munge
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/log/munge /var/lib/munge
chown munge:munge /run/munge /var/log/munge /var/lib/munge
chmod 755 /run/munge
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
  say "starting munged"
  rm -f /run/munge/munge.socket.2 /run/munge/munged.pid
  runuser -u munge -- /usr/sbin/munged 9>&- || die "munged did not start (see /var/log/munge/munged.log)"
  for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
  munge -n | unmunge >/dev/null 2>&1 || die "munge does not authenticate (see /var/log/munge/munged.log)"
fi

# ---------------------------------------------------------------- configuration
host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/slurm
chown slurm:slurm /var/spool/slurmctld /var/log/slurm /run/slurm
conf=$(cat <<EOF
# Written by demdeck scripts/slurm_up.sh: a single-node cluster on localhost for tests and CI.
ClusterName=demdeck
SlurmctldHost=${host}(127.0.0.1)
SlurmUser=slurm
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
SlurmdTimeout=300
InactiveLimit=0
KillWait=5
MinJobAge=300
MaxArraySize=10001
NodeName=${host} NodeAddr=127.0.0.1 CPUs=${cpus} RealMemory=${mem_mb} State=UNKNOWN
PartitionName=demdeck Nodes=${host} Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
)
changed=0
if [ ! -f /etc/slurm/slurm.conf ] || [ "$(cat /etc/slurm/slurm.conf)" != "$conf" ]; then
  printf '%s\n' "$conf" > /etc/slurm/slurm.conf
  changed=1
fi

# ---------------------------------------------------------------- daemons
alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
if [ $changed -eq 1 ]; then
  for pidf in /run/slurm/slurmd.pid /run/slurm/slurmctld.pid; do
    if alive "$pidf"; then kill "$(cat "$pidf")" 2>/dev/null || true; fi
  done
  for _ in $(seq 50); do alive /run/slurm/slurmctld.pid || alive /run/slurm/slurmd.pid || break; sleep 0.1; done
fi
if ! alive /run/slurm/slurmctld.pid; then
  say "starting slurmctld"
  /usr/sbin/slurmctld -i 9>&- || die "slurmctld did not start (see /var/log/slurm/slurmctld.log)"
fi
for _ in $(seq 100); do scontrol ping 2>/dev/null | grep -q "is UP" && break; sleep 0.2; done
scontrol ping 2>/dev/null | grep -q "is UP" || die "slurmctld does not answer (see /var/log/slurm/slurmctld.log)"
if ! alive /run/slurm/slurmd.pid; then
  say "starting slurmd"
  /usr/sbin/slurmd 9>&- || die "slurmd did not start (see /var/log/slurm/slurmd.log)"
fi

state=""
for _ in $(seq 150); do
  state=$(sinfo -h -n "$host" -o %T 2>/dev/null | head -1)
  case "$state" in idle*|mixed*|allocated*) break ;; down*|drain*) scontrol update nodename="$host" state=resume 2>/dev/null || true ;; esac
  sleep 0.2
done
case "$state" in idle*|mixed*|allocated*) ;; *) die "node $host is '${state:-unknown}', not idle (see /var/log/slurm/slurmd.log)" ;; esac
timeout 60 srun -N1 -n1 true >/dev/null 2>&1 || die "srun true does not run on $host (see /var/log/slurm/slurmd.log)"
say "up: partition demdeck, node $host, $cpus CPUs"
