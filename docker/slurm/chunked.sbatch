#!/usr/bin/env bash
# Chunked mapping of one long clip across a cluster, in three kinds of jobs on one workspace
# (a shared filesystem):
#   prepare   frames, features and matching (`reconstruct … --chunk-prepare`), then submits
#             an array of one task per window and the merge job, which waits for the whole
#             array (afterok: a failed window stops the merge, and a resubmitted task resumes);
#   window    array task I maps window I (`reconstruct … --only-chunk I`; the database is only
#             read, so the tasks run at the same time on one workspace);
#   merge     merges the windows natively and bundle-adjusts (`reconstruct … --chunk-merge`).
#
#   docker/slurm/chunked.sh OUT [sbatch options] -- RECONSTRUCT-ARGS…   (submits `prepare`)
#
# RECONSTRUCT-ARGS are `vq3d-colmap reconstruct`'s (the workspace, images or video, profile,
# --chunk-frames …), the same for every job. The job ids go to OUT/jobs.txt. VQ3D_RUNNER /
# VQ3D_BIN / VQ3D_IMAGE / VQ3D_BIND choose the binary or container as in array.sbatch.
#SBATCH --job-name=vq3d-chunked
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
    *) echo "chunked.sbatch: unknown VQ3D_RUNNER=${VQ3D_RUNNER} (native, apptainer, docker)" >&2; exit 1 ;;
  esac
}

if (($# < 2)); then
  echo "usage: chunked.sbatch prepare|window|merge OUT RECONSTRUCT-ARGS…" >&2
  exit 1
fi
step=$1 out=$2
shift 2
threads=(--threads "${SLURM_CPUS_PER_TASK:-1}")
case "$step" in
  prepare)
    # Ours to read: `windows N` is the last line of the step's output.
    report=$(vq3d reconstruct "$@" "${threads[@]}" --no-progress --chunk-prepare)
    printf '%s\n' "$report"
    n=$(printf '%s\n' "$report" | awk '$1 == "windows" { n = $2 } END { print n }')
    if ! [[ "$n" =~ ^[0-9]+$ ]] || ((n < 1)); then
      echo "chunked.sbatch: no window count in the prepare step's output" >&2
      exit 1
    fi
    here=${VQ3D_SLURM_DIR:-$(dirname "$(realpath "$0")")}
    array=$(sbatch --parsable --array="0-$((n - 1))" --job-name=vq3d-window \
      --cpus-per-task="${SLURM_CPUS_PER_TASK:-1}" --output="$out/slurm/%x-%A_%a.out" \
      "$here/chunked.sbatch" window "$out" "$@")
    array=${array%%;*}
    merge=$(sbatch --parsable --dependency="afterok:$array" --job-name=vq3d-merge \
      --cpus-per-task="${SLURM_CPUS_PER_TASK:-1}" --output="$out/slurm/%x-%j.out" \
      "$here/chunked.sbatch" merge "$out" "$@")
    merge=${merge%%;*}
    printf 'windows %s\narray %s\nmerge %s\n' "$n" "$array" "$merge" >>"$out/jobs.txt"
    ;;
  window)
    : "${SLURM_ARRAY_TASK_ID:?the window step runs as an array task}"
    vq3d reconstruct "$@" "${threads[@]}" --no-progress --parallel-chunks 1 --only-chunk "$SLURM_ARRAY_TASK_ID"
    ;;
  merge)
    vq3d reconstruct "$@" "${threads[@]}" --no-progress --chunk-merge
    ;;
  *)
    echo "chunked.sbatch: unknown step '$step' (prepare, window, merge)" >&2
    exit 1
    ;;
esac
