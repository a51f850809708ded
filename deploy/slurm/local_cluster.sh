# A throwaway one-node Slurm cluster on this machine, for tests (source this file).
# Debian's slurm-wlm daemons + munge, all state under one temp folder, free ports, stopped by
# vabs_slurm_down (the caller sets `trap vabs_slurm_down EXIT`). Needs root (or passwordless
# sudo) the first time, to apt-get install slurmctld slurmd slurm-client munge.
#
#   source deploy/slurm/local_cluster.sh
#   vabs_slurm_install || exit 77          # 77 = skip: cannot install here
#   trap vabs_slurm_down EXIT
#   vabs_slurm_up "$(mktemp -d)"           # exports SLURM_CONF; sbatch/srun/squeue work
#
# Works as root with: ProctrackType=proctrack/linuxproc, TaskPlugin=task/none (no cgroups in
# a container), SelectType=select/cons_tres with CR_CPU, one node with 2 CPUs.

VABS_SLURM_PACKAGES=(slurmctld slurmd slurm-client munge)

vabs_slurm_log() { echo "slurm-test: $*" >&2; }

# Installs the Debian packages if any is missing (idempotent). Returns 1 if it cannot.
vabs_slurm_install() {
  local missing=() p
  for p in "${VABS_SLURM_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
      missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    sudo -n true 2>/dev/null || { vabs_slurm_log "need root to install ${missing[*]}"; return 1; }
    sudo="sudo -n"
  fi
  vabs_slurm_log "installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # A fresh machine may have no package lists yet.
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null 2>&1 || {
    $sudo apt-get update -qq >/dev/null 2>&1
    $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  } || { vabs_slurm_log "apt-get install ${missing[*]} failed"; return 1; }
}

# Prints a TCP port nobody listens on now (the kernel's ephemeral pick).
vabs_free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'
}

# Starts munged, slurmctld and slurmd with all state under $1; waits for the node to be idle.
vabs_slurm_up() {
  local root=$1
  VABS_SLURM_ROOT=$root
  mkdir -p "$root"/{etc,munge,state,spool,log,run} "$root/spool/slurmd-$(hostname -s)"
  chmod 700 "$root/munge"
  local host mem_mb ctld_port slurmd_port
  host=$(hostname -s)
  mem_mb=$(awk '/^MemTotal:/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)
  ctld_port=$(vabs_free_port)
  slurmd_port=$(vabs_free_port)
  while [ "$slurmd_port" = "$ctld_port" ]; do slurmd_port=$(vabs_free_port); done

  # munge: a fresh key and a private socket, so a system munged (if any) is left alone.
  dd if=/dev/urandom of="$root/munge/munge.key" bs=1024 count=1 status=none
  chmod 400 "$root/munge/munge.key"
  munged --force --key-file="$root/munge/munge.key" --socket="$root/munge/munge.socket" \
    --pid-file="$root/munge/munged.pid" --log-file="$root/log/munged.log" \
    --seed-file="$root/munge/munged.seed" || { vabs_slurm_log "munged failed"; return 1; }

  export SLURM_CONF=$root/etc/slurm.conf
  cat >"$SLURM_CONF" <<EOF
# One-node test cluster written by deploy/slurm/local_cluster.sh
ClusterName=vabstest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$root/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$root/state
SlurmdSpoolDir=$root/spool/slurmd-%n
SlurmctldPidFile=$root/run/slurmctld.pid
SlurmdPidFile=$root/run/slurmd.pid
SlurmctldLogFile=$root/log/slurmctld.log
SlurmdLogFile=$root/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SwitchType=switch/none
MpiDefault=none
MailProg=/bin/true
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=300
SchedulerParameters=sched_interval=1
NodeName=$host NodeAddr=127.0.0.1 CPUs=2 RealMemory=$mem_mb State=UNKNOWN
# FORCE:2 lets the mostly idle coordinator share a CPU with a worker on this small node.
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:2
EOF
  # The marker in the daemons' environment (inherited by slurmstepd) lets vabs_slurm_down
  # find this cluster's processes, and only them.
  VABS_SLURM_CLUSTER=$root slurmctld -c -f "$SLURM_CONF" ||
    { vabs_slurm_log "slurmctld failed"; return 1; }
  VABS_SLURM_CLUSTER=$root slurmd -f "$SLURM_CONF" || { vabs_slurm_log "slurmd failed"; return 1; }

  local i state
  for i in $(seq 1 60); do
    state=$(sinfo -h -n "$host" -o %T 2>/dev/null | head -1)
    [ "$state" = "idle" ] && { vabs_slurm_log "node $host idle after ${i}x0.5 s"; return 0; }
    sleep 0.5
  done
  vabs_slurm_log "node $host never became idle (state: ${state:-none}); logs in $root/log"
  tail -20 "$root/log/slurmctld.log" "$root/log/slurmd.log" >&2 2>/dev/null
  return 1
}

# TERMs the daemons named by the pid files together, then waits up to 5 s each (then KILL).
vabs_stop_pids() {
  local f pid i pids=()
  for f in "$@"; do [ -f "$f" ] && pids+=("$(cat "$f")"); done
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do
    for i in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  done
}

# Stops what vabs_slurm_up started, in reverse order: cancels the cluster's jobs (Slurm then
# kills their processes), stops slurmd, slurmctld and munged by pid file, and last kills any
# slurmstepd of this cluster left behind (found by the marker in its environment; never by
# name).
vabs_slurm_down() {
  local root=${VABS_SLURM_ROOT:-}
  [ -n "$root" ] || return 0
  local f pid i
  if [ -f "$root/run/slurmctld.pid" ] && kill -0 "$(cat "$root/run/slurmctld.pid")" 2>/dev/null; then
    scancel --quiet --user="$(id -un)" 2>/dev/null || true
    for i in $(seq 1 40); do
      [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break
      sleep 0.5
    done
  fi
  # slurmd and slurmctld together, then munged (they need it while they stop).
  vabs_stop_pids "$root/run/slurmd.pid" "$root/run/slurmctld.pid"
  vabs_stop_pids "$root/munge/munged.pid"
  # environ is NUL-separated: one grep over all of them, whole entries only.
  for f in $(grep -lzxsF "VABS_SLURM_CLUSTER=$root" /proc/[0-9]*/environ 2>/dev/null); do
    pid=${f#/proc/}
    pid=${pid%/environ}
    [ "$pid" != "$$" ] || continue
    vabs_slurm_log "killing leftover process $pid of this cluster"
    kill -9 "$pid" 2>/dev/null || true
  done
  VABS_SLURM_ROOT=
}
