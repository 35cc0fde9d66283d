# Sourced by benchmarks/run_gpu.sh and benchmarks/experiments/run_gpu.sh after they set
# $out (the results folder) and $steps (",a,b,": the steps asked for): the GPU's identity in
# $out/nvidia-smi.csv, Warp's kernel cache, and step NAME LIMIT CMD..., which runs CMD under
# a time limit only when NAME was asked for, logs it to $out/NAME.log and prints its tail.
mkdir -p "$out"
export FURAO_WARP_CACHE=${FURAO_WARP_CACHE:-${TMPDIR:-/tmp}/furao-warp-cache}
nvidia-smi --query-gpu=name,driver_version,clocks.max.sm,memory.total --format=csv \
  > "$out/nvidia-smi.csv" 2>&1
step() {
  local name=$1 limit=$2 start rc
  shift 2
  case $steps in *",$name,"*) ;; *) return 0 ;; esac
  start=$(date +%s)
  timeout "$limit" "$@" > "$out/$name.log" 2>&1
  rc=$?
  echo "== $name: rc=$rc in $(( $(date +%s) - start )) s"
  tail -n "${TAIL:-12}" "$out/$name.log"
}
