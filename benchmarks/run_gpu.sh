#!/usr/bin/env bash
# The product's GPU figures in one sitting: the CUDA / NVIDIA-OpenCL test subset, the horizon
# estimator beside the hemisphere (Warp CUDA and OpenCL on the same GPU, Full HD), the stage
# table, the mesh frame and the viewer's light drag (with its frame encoding alone).
#
#   bash benchmarks/run_gpu.sh OUTDIR [STEPS]     (warp-lang and pyopencl importable)
#
# STEPS: a comma-separated subset of tests,horizon,frame,table,scene,viewer (default: all), run in
# that order. Each step has its own time limit so that one slow step cannot take the others
# with it; logs and JSON results land in OUTDIR. GPU variant studies (kernel experiments,
# profiles) are benchmarks/experiments/run_gpu.sh.
set -u
out=${1:-gpu-results}
steps=",${2:-tests,horizon,frame,table,scene,viewer},"
. "$(dirname "$0")/gpu_steps.sh"
# in one process (the project's addopts would start pytest-xdist workers)
step tests 240 python3 -m pytest -q -p no:cacheprovider -o "addopts=-ra -m 'not timing'" \
  tests/test_stages.py tests/test_horizon.py \
  tests/test_strand.py tests/test_direction.py tests/test_warp.py tests/test_pipeline.py \
  tests/test_replay.py tests/test_docs.py -k "cuda or nvidia"
step horizon 300 python3 benchmarks/bench_horizon_gpu.py --warp warp:cuda:0 --opencl nvidia \
  --out "$out"
step frame 90 sh -c "python3 benchmarks/bench_frame_call.py --backend warp:cuda:0 --out '$out' \
  && python3 benchmarks/bench_frame_call.py --backend opencl:nvidia --views texture --out '$out'"
step table 120 python3 -m furao.cli bench table --backends warp:cuda:0 opencl:nvidia \
  --out "$out" --no-progress
step scene 90 python3 benchmarks/bench_scene.py --gpu --methods horizon,hemisphere --out "$out"
step viewer 120 sh -c "python3 benchmarks/bench_encode.py --size 1920x1080 --seconds 1 \
  --out '$out'; python3 benchmarks/bench_viewer.py drag --backend warp:cuda:0 \
  --size 1920x1080 --client ws --rate 120 --seconds 10 --out '$out'"
