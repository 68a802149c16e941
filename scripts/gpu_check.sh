#!/usr/bin/env bash
# warpcage on a CUDA GPU in one go: the tests, the Warp stages of the prepared cases, the CPU/CUDA
# comparison and the peak GPU memory at 1M and 4M faces. Everything goes under $OUT (default ./out):
#   gpu.txt      Warp's and the driver's view of the machine
#   tests.log    the test files on cuda:0 (tests that need pymeshlab skip)
#   stages.log   per-stage times as they run
#   cuda.json    the per-stage record (cuda.npz: the cages' vertices), peak GPU memory per case
#   compare.txt  CPU against CUDA, case by case: validity, same triangles, vertex distance, speed-ups
#   large.md     generate_cage end to end at 1M and 4M faces (large.json, large.log), peak memory
#
# SKIP_TESTS=1, SKIP_STAGES=1 or SKIP_LARGE=1 leave a part out (compare then reads the cuda.json already in $OUT);
# DEVICE (default cuda:0) names another Warp device, CASES and CPU_RECORD other inputs.
# Needs a CUDA GPU and python with warp-lang, numpy, trimesh, pytest and hypothesis importable
# (PYTHONPATH will do), and pymeshlab for the large models (the tests that need it skip without it);
# not an installed warpcage (this checkout is used). Made
# beforehand where pymeshlab is, and carried in .device/ (git-ignored, about 11 MB):
#   python scripts/device_stages.py prepare --out .device/cases --scale
#   python scripts/device_stages.py run --cases .device/cases --device cpu --out .device/cpu.json
set -u -o pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out}
DEVICE=${DEVICE:-cuda:0}
CASES=${CASES:-.device/cases}
CPU_RECORD=${CPU_RECORD:-.device/cpu.json}
mkdir -p "$OUT"
for needed in "$CASES/cases.json" "$CASES/models/manifest.json" "$CPU_RECORD"; do
    [ -f "$needed" ] || { echo "missing $needed (see the head of $0)" >&2; exit 2; }
done

# this checkout as the warpcage package (kernels/ is installed as warpcage.kernels)
SITE=$(mktemp -d)
cp -r warpcage "$SITE/warpcage" && cp -r kernels "$SITE/warpcage/kernels"
# PYTHONSAFEPATH: not the working directory first on sys.path, where warpcage/ lacks its kernels
export PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}" PYTHONSAFEPATH=1 PYTHONUNBUFFERED=1 WARPCAGE_MODELS="$CASES/models"
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$SITE/kernel-cache}  # kernels compiled once, for tests and stages

python - > "$OUT/gpu.txt" 2>&1 <<'PY'
import warp as wp
import warpcage
wp.init()
print("warpcage from", warpcage.__file__)
print("warp", wp.config.version, "devices", [str(d) for d in wp.get_devices()])
for d in wp.get_cuda_devices():
    print(d, d.name, f"sm_{d.arch}", f"{d.total_memory / 2**30:.1f} GiB", "mempool", wp.is_mempool_enabled(d))
PY
nvidia-smi >> "$OUT/gpu.txt" 2>&1 || true
python -c "import warp as wp, sys; wp.init(); wp.get_device('$DEVICE')" \
    || { echo "Warp sees no device $DEVICE (see $OUT/gpu.txt)" >&2; exit 1; }

tests=0 runs=0 large=0
if [ -z "${SKIP_LARGE:-}" ]; then
    echo "large models on $DEVICE ..."
    python scripts/large_models.py --device "$DEVICE" --out "$OUT/large" > "$OUT/large.log" 2>&1
    large=$?
fi

if [ -z "${SKIP_TESTS:-}" ]; then
    echo "tests on $DEVICE ..."
    # TESTS_TIMEOUT (seconds, default none) interrupts pytest as Ctrl-C would: its summary is still written
    WARPCAGE_TEST_DEVICE=$DEVICE timeout -s INT "${TESTS_TIMEOUT:-0}" \
        python -m pytest -q -ra --tb=short -p no:cacheprovider tests > "$OUT/tests.log" 2>&1
    tests=$?
fi

if [ -z "${SKIP_STAGES:-}" ]; then
    echo "Warp stages on $DEVICE ..."
    stages() { python scripts/device_stages.py run --cases "$CASES" --device "$DEVICE" --out "$OUT/cuda.json" "$@"; }
    {
        stages --skip igea_x4,igea_x16 \
            && stages --only igea_x4 --append \
            && stages --only igea_x16 --append   # each large case in its own process: its own peak memory
    } > "$OUT/stages.log" 2>&1
    runs=$?
fi

python scripts/device_stages.py compare "$CPU_RECORD" "$OUT/cuda.json" > "$OUT/compare.txt" 2>&1
compared=$?
rm -rf "$SITE"
echo "large: exit $large; tests: exit $tests; stages: exit $runs; compare: exit $compared (details under $OUT)"
[ $large -eq 0 ] && [ $tests -eq 0 ] && [ $runs -eq 0 ] && [ $compared -eq 0 ]
