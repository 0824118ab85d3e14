#!/bin/bash
# usage: scripts/thread_cpu.sh BIN PREFIX [--set K=V ...]
# Per-thread CPU time and run slices (/proc/<pid>/task/<tid>/schedstat) of a 6 s
# `BIN serve` with an external force, measured from 1.5 s to 5.5 s. Needs bc.
BIN=$1; PREFIX=$2; shift 2
$BIN serve --prefix $PREFIX --duration 6 --set excitation.source=external "$@" >/dev/null 2>/dev/null &
PID=$!
sleep 1.5
declare -A A B N
for t in /proc/$PID/task/*; do tid=${t##*/}; N[$tid]=$(cat $t/comm); read a b c < $t/schedstat; A[$tid]="$a $c"; done
sleep 4
for t in /proc/$PID/task/*; do tid=${t##*/}; read a b c < $t/schedstat; B[$tid]="$a $c"; done
for tid in "${!A[@]}"; do
  set -- ${A[$tid]}; a0=$1; c0=$2; set -- ${B[$tid]:-$a0 $c0}; a1=$1; c1=$2
  printf "%-14s cpu %8.2f ms/s  slices %6.0f /s\n" "${N[$tid]}" $(echo "($a1-$a0)/4/1000000" | bc -l) $(echo "($c1-$c0)/4" | bc -l)
done | sort
wait $PID
