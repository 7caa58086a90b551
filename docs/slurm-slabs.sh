#!/usr/bin/env bash
# One problem spread over 4 machines with Slurm: one job of 4 tasks (one
# GPU each) whose srun step starts them together, each reconstructing its
# part (vkem reads SLURM_PROCID and SLURM_NTASKS: --slab auto), then the
# stitch. The scan and the output live on the shared file system, where
# the parts also meet (OUTPUT.exchange, beside the output).
#   sbatch docs/slurm-slabs.sh /shared/xrf/scan /shared/xrf/rec [RECONSTRUCT_OPTIONS]
# An array job is not the form for this: its tasks may start at different
# times, and a part waits at most --exchange-timeout for its peers.
#SBATCH --job-name=vkem-slabs
#SBATCH --nodes=4
#SBATCH --ntasks=4
#SBATCH --ntasks-per-node=1
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --mem=0
#SBATCH --time=12:00:00
#SBATCH --output=vkem-slabs-%j.out
set -euo pipefail
scan=${1:?usage: sbatch slurm-slabs.sh SCAN OUTPUT [RECONSTRUCT_OPTIONS]}
out=${2:?usage: sbatch slurm-slabs.sh SCAN OUTPUT [RECONSTRUCT_OPTIONS]}
shift 2
# A part that fails ends the step (its peers stop on its `failed` file).
srun --kill-on-bad-exit=1 vkem reconstruct "$scan" -o "$out" --slab auto "$@"
vkem stitch "$out"
