#!/usr/bin/env bash
# Every GPU figure of the project in one sitting: the CUDA / NVIDIA-OpenCL test subset, then
# the Warp variant benchmark, the OpenCL variant benchmark (beside Warp CUDA), the stage table
# (Warp CUDA beside NVIDIA OpenCL) and the mesh frame.
#
#   bash benchmarks/run_gpu.sh OUTDIR [STEPS]     (warp-lang and pyopencl importable)
#
# STEPS: a comma-separated subset of warp,opencl,horizon_classes,table,tests,scene,profile,
# profile_lstar, profile_ssao (default: all but the profiles), run in that order (the tests reuse the kernels
# the benchmarks compiled). "profile" runs benchmarks/experiments/profile_gpu.py under Nsight Compute (ncu)
# and lists the compiled kernels' registers, shared memory and spills (cuobjdump);
# "profile_lstar" profiles only the Warp L* and L*a*b* kernels, "profile_ssao" only the quad
# and quadclass SSAO kernels (with the shared-memory tables: wavefronts, bank conflicts).
#
# Each step has its own time limit so that one slow step cannot take the others with it; the
# logs and JSON results land in OUTDIR, packed into OUTDIR.tar.gz at the end.
set -u
out=${1:-gpu-results}
steps=",${2:-warp,opencl,horizon_classes,table,tests,scene},"
. "$(dirname "$0")/../gpu_steps.sh"
step warp 240 python3 benchmarks/experiments/bench_warp_gpu.py --device warp:cuda:0 --out "$out"
step opencl 150 python3 benchmarks/experiments/bench_opencl_gpu.py --device nvidia --peer warp:cuda:0 \
  --out "$out"
step horizon_classes 120 python3 benchmarks/experiments/horizon_classes_gpu.py --out "$out"
step table 70 python3 -m furao.cli bench table --backends warp:cuda:0 opencl:nvidia \
  --out "$out" --no-progress
# in one process (the project's addopts would start pytest-xdist workers)
step tests 180 python3 -m pytest -q -p no:cacheprovider -o "addopts=-ra -m 'not timing'" \
  tests/test_stages.py tests/test_colour.py \
  tests/test_warp.py benchmarks/experiments -k "(cuda or nvidia) and not test_warp.py or cuda"
step scene 60 python3 benchmarks/bench_scene.py --gpu --out "$out"
step profile 300 ncu --profile-from-start off --clock-control none --print-units base \
  --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
  --section SchedulerStats --section ComputeWorkloadAnalysis --section MemoryWorkloadAnalysis \
  --section InstructionStats python3 benchmarks/experiments/profile_gpu.py
step profile_lstar 120 ncu --profile-from-start off --clock-control none --print-units base \
  --kernel-name regex:'lstar|lab4|lab1w' --section SpeedOfLight --section MemoryWorkloadAnalysis \
  --section MemoryWorkloadAnalysis_Tables --section WarpStateStats --section Occupancy \
  --section InstructionStats python3 benchmarks/experiments/profile_gpu.py --no-scene
step profile_ssao 300 ncu --profile-from-start off --clock-control none --print-units base \
  --kernel-name regex:'ssao_quad' --section SpeedOfLight --section Occupancy \
  --section WarpStateStats --section SchedulerStats --section ComputeWorkloadAnalysis \
  --section MemoryWorkloadAnalysis --section MemoryWorkloadAnalysis_Tables \
  --section InstructionStats python3 benchmarks/experiments/profile_gpu.py --no-scene
case $steps in *",profile,"*)
  find "$FURAO_WARP_CACHE" -name '*.cubin' -exec cuobjdump -res-usage {} \; \
    > "$out/resources.txt" 2>&1 ;;
esac
tar -czf "$out.tar.gz" -C "$(dirname "$out")" "$(basename "$out")"
