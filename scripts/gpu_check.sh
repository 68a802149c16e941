#!/usr/bin/env bash
# warpcage on a CUDA GPU in one go: the tests and generate_cage end to end at 1M and 4M faces, with
# their peak GPU memory. Everything goes under $OUT (default ./out):
#   gpu.txt      Warp's and the driver's view of the machine
#   tests.log    the test files on cuda:0 (tests that need pymeshlab skip)
#   large.md     generate_cage end to end at 1M and 4M faces (large.json, large.log), peak memory
#
# SKIP_TESTS=1 or SKIP_LARGE=1 leave a part out; DEVICE (default cuda:0) names another Warp device.
# The models are read from $WARPCAGE_MODELS (default ../shared/models).
# Needs a CUDA GPU and python with warp-lang, numpy, trimesh, pytest and hypothesis importable
# (PYTHONPATH will do), and pymeshlab for the large models (the tests that need it skip without it);
# not an installed warpcage (this checkout is used).
set -u -o pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out}
DEVICE=${DEVICE:-cuda:0}
mkdir -p "$OUT"

# this checkout as the warpcage package (kernels/ is installed as warpcage.kernels)
SITE=$(mktemp -d)
cp -r warpcage "$SITE/warpcage" && cp -r kernels "$SITE/warpcage/kernels"
# PYTHONSAFEPATH: not the working directory first on sys.path, where warpcage/ lacks its kernels
export PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}" PYTHONSAFEPATH=1 PYTHONUNBUFFERED=1
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$SITE/kernel-cache}  # kernels compiled once, for the tests and the large models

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

tests=0 large=0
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

rm -rf "$SITE"
echo "large: exit $large; tests: exit $tests (details under $OUT)"
[ $large -eq 0 ] && [ $tests -eq 0 ]
