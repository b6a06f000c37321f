#!/bin/bash
# A flotilla study as a Slurm job array: array task K of N runs shard K/N into PARTS/part-K.
#
#   sbatch --array=0-7 examples/studies/slurm.sbatch assets/studies/collision_soft_vs_barrier.toml out/collision
#   flotilla study merge out/collision/merged out/collision/part-*     # when every task is done
#
# The array indices must be 0..N-1 (SLURM_ARRAY_TASK_COUNT is N). Each task runs its share of
# the runs over the CPUs Slurm gives it (--cpus-per-task), each run on one thread. A task that
# is requeued or resubmitted resumes its part without redoing the runs it finished.
# FLOTILLA names the binary (default: `flotilla` on PATH).
#SBATCH --job-name=flotilla-study
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
study=${1:?usage: sbatch --array=0-N-1 slurm.sbatch STUDY.toml PARTS_DIR}
parts=${2:?usage: sbatch --array=0-N-1 slurm.sbatch STUDY.toml PARTS_DIR}
k=${SLURM_ARRAY_TASK_ID:?not a Slurm array task}
n=${SLURM_ARRAY_TASK_COUNT:?not a Slurm array task}
mkdir -p "$parts"
exec "${FLOTILLA:-flotilla}" study "$study" --out "$parts/part-$k" --shard "$k/$n" \
  --jobs "${SLURM_CPUS_PER_TASK:-1}" --resume
