#!/usr/bin/env bash
# The follow-up job of a batch array: rebuilds OUT/summary.{json,csv,md} from the workspaces.
#
#   sbatch --dependency=afterany:<array job id> docker/slurm/summary.sbatch OUT
# Same VQ3D_RUNNER / VQ3D_BIN / VQ3D_IMAGE / VQ3D_BIND variables as array.sbatch.
#SBATCH --job-name=vq3d-summary
#SBATCH --cpus-per-task=1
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
    *) echo "summary.sbatch: unknown VQ3D_RUNNER=${VQ3D_RUNNER} (native, apptainer, docker)" >&2; exit 1 ;;
  esac
}

if (($# != 1)); then
  echo "usage: sbatch --dependency=afterany:JOB summary.sbatch OUT" >&2
  exit 1
fi
vq3d batch --summarize "$1"
