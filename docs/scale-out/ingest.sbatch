#!/bin/bash
# Ingest one folder of sessions into one catalog with N Slurm workers:
#   sbatch --array=0-7 docs/scale-out/ingest.sbatch /data/sessions /shared/catalog
#   sbatch --array=0-7 docs/scale-out/ingest.sbatch /data/sessions s3://robot-data/mumi
# Each array task ingests its shard (`--shard I/N`, a split by session content hash, the
# same on every node), so the eight together ingest every session once. A catalog folder
# must be on a filesystem every node mounts with working `flock` (NFSv4, CephFS, GPFS,
# Lustre mounted with `-o flock`): commits and the same-session check are serialised by
# advisory locks under CATALOG/_locks. A catalog on object storage needs a store with
# conditional puts (AWS S3, MinIO, Ceph RGW, R2, SeaweedFS) and the AWS_* variables in the
# job's environment (sbatch passes the submitter's: export AWS_ENDPOINT_URL,
# AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION first). A task that fails can simply be resubmitted: what
# it had committed is skipped, what a killed worker left half-written is cleared.
#SBATCH --job-name=mumi-ingest
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=02:00:00
#SBATCH --output=mumi-ingest-%A_%a.log
set -euo pipefail
SOURCES=${1:?sessions folder}
CATALOG=${2:?catalog folder or s3:// URL}
N=${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=0-(N-1)}
I=${SLURM_ARRAY_TASK_ID}
# rayon, inside one worker, uses the cores Slurm gave it.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec mumi ingest --catalog "$CATALOG" --shard "$I/$N" "$SOURCES"
