#!/usr/bin/env bash
# The FetchStack2 search: one factor at a time against the defaults, sparse reward, 100
# scripted demos, 50 test episodes per epoch, epochs of 50 cycles (2 episodes of 100 steps, 40
# optimisation steps each) = 10k env steps per epoch, every run in --precision auto: bf16 where the CPU
# has it natively (the speed issue's step, whose learning equivalence is checked in
# results/pick_and_place_bf16), fp32 elsewhere; the seed file's machine line says which (native bf16 matmuls: True/False).
# An arm's own --precision (the -fp32 arms) comes after this one and wins: the seed file's command shows both.
# Usage: results/stack_search/run.sh ARM EPOCHS SEED... [-- extra oe.py flags]
#   ARM names the folder (results/stack_search/ARM); the flags after -- are the arm's factor.
set -eu
arm=$1 epochs=$2; shift 2
. "$(dirname "$0")/../variants.sh"
run_seeds stack_search "$arm" "--env FetchStack2 --epochs $epochs --cycles 50 --test-episodes 50 --precision auto" "$@"
