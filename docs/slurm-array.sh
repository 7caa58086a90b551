#!/usr/bin/env bash
# A Slurm job array that reconstructs a manifest's scans with vkem batch:
#   sbatch docs/slurm-array.sh /shared/scans/manifest.json [BATCH_OPTIONS]
# Each array task takes every 8th scan, from its own index: vkem batch
# reads SLURM_ARRAY_TASK_ID, _COUNT, _MIN and _STEP, so no --shard is
# needed. A task that is rerun (or the whole array, after a failure)
# skips the scans whose outputs are complete. Each task writes its summary
# next to the manifest, batch-summary-shard-I-of-8.csv and .json.
#SBATCH --job-name=vkem-batch
#SBATCH --array=0-7
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --time=02:00:00
#SBATCH --output=vkem-batch-%A_%a.out
set -euo pipefail
manifest=${1:?usage: sbatch slurm-array.sh MANIFEST.json [BATCH_OPTIONS]}
shift
# One cache for every task: the sensitivities of a problem are computed by
# the first task that needs them and read by the others (entries are
# written whole and renamed into place, so concurrent tasks are safe).
export VKEM_CACHE_DIR=${VKEM_CACHE_DIR:-$(dirname "$manifest")/vkem-cache}
exec vkem batch "$manifest" "$@"
