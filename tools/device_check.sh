#!/usr/bin/env bash
# One command for a GPU check, on whatever adapter wgpu picks (WGPU_ADAPTER_NAME, WGPU_BACKEND
# choose): the adapter, the kernel self-check, parity of both fixtures against their golden
# files, every benchmark, and the PyTorch (and ONNX Runtime) references in the same run where
# torch is installed. Under 5 minutes on a GPU; a log per step under OUT (default out/device-check).
#
#   tools/device_check.sh [OUT]
set -uo pipefail
out=${1:-out/device-check}
mkdir -p "$out"
cargo build --release --locked --benches --bin humanflow >"$out/build.log" 2>&1 || { tail -30 "$out/build.log"; exit 1; }
bin=target/release/humanflow
status=0
step() { # name, command…
  local name=$1; shift
  echo "== $name"
  local t0=$SECONDS
  if "$@" >"$out/$name.log" 2>&1; then echo "   ok ($((SECONDS - t0)) s)"; else echo "   FAILED ($((SECONDS - t0)) s): $out/$name.log"; status=1; fi
  grep -E "^(adapter|shader-f16|subgroups|call|track|act|Tracker|f16 vs|FMA|  *[0-9]+ intermediates|  max|.*error)" "$out/$name.log" | head -40
}
step info "$bin" info --self-check
step verify-small "$bin" verify tests/fixtures/small/model.safetensors tests/fixtures/small/golden.safetensors
step verify-paper "$bin" verify tests/fixtures/paper/model.safetensors.gz tests/fixtures/paper/golden.safetensors
step end-to-end cargo bench --locked --bench end_to_end -- --runs 20
step kernels cargo bench --locked --bench kernels -- --reps 20
if python3 -c "import torch" 2>/dev/null; then
  step reference python3 tools/bench_reference.py --runs 10
else
  echo "== reference: torch is not installed here (pip install -r tools/requirements.txt)"
fi
echo "logs: $out"
exit $status
