#!/usr/bin/env bash
# Submits chunked mapping of one clip to Slurm (see chunked.sbatch): the prepare job, which
# submits the windows' array and the merge job once it knows how many windows there are.
#
#   docker/slurm/chunked.sh OUT [sbatch options for the jobs] -- RECONSTRUCT-ARGS…
#
# Prints `prepare JOB`; OUT/jobs.txt gets `windows N`, `array JOB` and `merge JOB` when the
# prepare job has run. Slurm's logs go to OUT/slurm/.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
if (($# < 3)); then
  echo "usage: chunked.sh OUT [sbatch options] -- RECONSTRUCT-ARGS…" >&2
  exit 1
fi
mkdir -p "$1/slurm"
out=$(realpath "$1")
shift
opts=()
while (($#)) && [[ $1 != -- ]]; do
  opts+=("$1")
  shift
done
if [[ ${1:-} != -- ]]; then
  echo "chunked.sh: put -- before reconstruct's arguments" >&2
  exit 1
fi
shift
: >"$out/jobs.txt"
prepare=$(VQ3D_SLURM_DIR="$here" sbatch --parsable --job-name=vq3d-prepare --output="$out/slurm/%x-%j.out" \
  --export=ALL,VQ3D_SLURM_DIR="$here" "${opts[@]}" "$here/chunked.sbatch" prepare "$out" "$@")
echo "prepare ${prepare%%;*}"
