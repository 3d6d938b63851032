#!/usr/bin/env bash
# One task of a batch array: task I runs the I-th clip of the manifest.
#
#   sbatch --array=0-$((N-1)) docker/slurm/array.sbatch MANIFEST OUT [more `batch` options]
# (docker/slurm/submit.sh counts the clips and submits this and the summary job for you.)
#
# The binary: by default `vq3d-colmap` on PATH (or $VQ3D_BIN) on a shared filesystem. Set
# VQ3D_RUNNER=apptainer (VQ3D_IMAGE=vq3d-colmap.sif) or VQ3D_RUNNER=docker
# (VQ3D_IMAGE=vq3d-colmap) to run it from the container; VQ3D_BIND names the shared folder to
# mount (default: the current folder).
#SBATCH --job-name=vq3d-batch
#SBATCH --cpus-per-task=2
#SBATCH --ntasks=1
set -euo pipefail

vq3d() {
  case "${VQ3D_RUNNER:-native}" in
    native) "${VQ3D_BIN:-vq3d-colmap}" "$@" ;;
    apptainer | singularity)
      "${VQ3D_RUNNER}" exec --bind "${VQ3D_BIND:-$PWD}" "${VQ3D_IMAGE:?set VQ3D_IMAGE to the .sif}" vq3d-colmap "$@" ;;
    docker)
      docker run --rm --user "$(id -u):$(id -g)" -v "${VQ3D_BIND:-$PWD}:${VQ3D_BIND:-$PWD}" -w "$PWD" \
        "${VQ3D_IMAGE:-vq3d-colmap}" "$@" ;;
    *) echo "array.sbatch: unknown VQ3D_RUNNER=${VQ3D_RUNNER} (native, apptainer, docker)" >&2; exit 1 ;;
  esac
}

if (($# < 2)); then
  echo "usage: sbatch --array=0-(N-1) array.sbatch MANIFEST OUT [batch options]" >&2
  exit 1
fi
manifest=$1 out=$2
shift 2
: "${SLURM_ARRAY_TASK_ID:?not running as a Slurm array task}"
# --resume: a requeued or resubmitted task continues its clip instead of refusing it.
# Exit status: 0 clip ok, 2 clip failed (recorded in OUT/<id>/batch.json), 1 could not run.
vq3d batch "$manifest" --out "$out" --index "$SLURM_ARRAY_TASK_ID" --jobs 1 \
  --threads-per-job "${SLURM_CPUS_PER_TASK:-1}" --resume "$@"
