#!/usr/bin/env bash
# Submits a batch to Slurm: a job array with one task per clip of MANIFEST, then a summary job
# that runs once the whole array has ended (afterany: also when some tasks failed).
#
#   docker/slurm/submit.sh MANIFEST OUT [sbatch options for the array, e.g. --cpus-per-task=4 -p cpu]
#
# Prints the two job ids ("array JOB", "summary JOB"). Slurm's own logs go to OUT/slurm/.
# VQ3D_RUNNER / VQ3D_BIN / VQ3D_IMAGE / VQ3D_BIND select the binary or container (see
# array.sbatch); they are passed to the jobs through sbatch's default --export=ALL.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

if (($# < 2)); then
  echo "usage: submit.sh MANIFEST OUT [sbatch options for the array]" >&2
  exit 1
fi
manifest=$(realpath "$1")
mkdir -p "$2"
out=$(realpath "$2")
shift 2
mkdir -p "$out/slurm"

count_clips() {
  case "${VQ3D_RUNNER:-native}" in
    native) "${VQ3D_BIN:-vq3d-colmap}" batch "$manifest" --count ;;
    apptainer | singularity)
      "${VQ3D_RUNNER}" exec --bind "${VQ3D_BIND:-$PWD}" "${VQ3D_IMAGE:?set VQ3D_IMAGE}" vq3d-colmap batch "$manifest" --count ;;
    docker)
      # As the tasks run it: the caller's uid (who can read the manifest), the same paths.
      docker run --rm --user "$(id -u):$(id -g)" -v "${VQ3D_BIND:-$PWD}:${VQ3D_BIND:-$PWD}" -w "$PWD" \
        "${VQ3D_IMAGE:-vq3d-colmap}" batch "$manifest" --count ;;
    *) echo "submit.sh: unknown VQ3D_RUNNER=${VQ3D_RUNNER}" >&2; exit 1 ;;
  esac
}

# Also validates the manifest: a bad one stops here, before anything is queued.
n=$(count_clips)
if ! [[ "$n" =~ ^[0-9]+$ ]] || ((n < 1)); then
  echo "submit.sh: cannot count the clips of $manifest (got '$n')" >&2
  exit 1
fi

array=$(sbatch --parsable --array="0-$((n - 1))" --output="$out/slurm/%x-%A_%a.out" "$@" \
  "$here/array.sbatch" "$manifest" "$out")
array=${array%%;*}
summary=$(sbatch --parsable --dependency="afterany:$array" --output="$out/slurm/%x-%j.out" \
  "$here/summary.sbatch" "$out")
summary=${summary%%;*}
echo "array $array"
echo "summary $summary"
