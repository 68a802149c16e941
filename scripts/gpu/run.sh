#!/usr/bin/env bash
# warpcage on a CUDA GPU machine without network access, from what scripts/gpu/stage.sh made.
# Two copies of the working tree, back to back on the same machine (files in $HOME survive between them):
#   1. with .device/gpu-a:   bash scripts/gpu/run.sh stash     (keeps the first half in $HOME/stash)
#   2. with .device/gpu-b:   bash scripts/gpu/run.sh [tests|large|deform|all|decimate ...]   (default all; several words run each)
# The second unpacks Warp, pymeshlab, trimesh and the models into $HOME, then runs
#   tests: the whole pytest suite with WARPCAGE_TEST_DEVICE=$DEVICE (pytest-xdist workers if present);
#   large: scripts/large_models.py on $DEVICE, if pymeshlab imports: the model as wp.arrays on the device
#          (cleaned there), then the clean-up alone per model, device against host (the JSON's cleanup rows;
#          written after the cases' rows, so a run cut by LARGE_TIMEOUT keeps those). INPUT=numpy: numpy input.
#   deform: scripts/deform_benchmark.py on $DEVICE: MVC and Green binding of 100k and 1M points to a cage of igea.
#   profile (not part of all): scripts/profile_cage.py on $DEVICE for each PROFILE_CASES entry (model:vertices[:sync[:decimator]]).
#   decimate (not part of all): scripts/decimate_benchmark.py on $DEVICE, if pymeshlab imports: pymeshlab's
#          decimation against the Warp decimator, alone and in generate_cage end to end.
# It runs the commit that stage.sh packed (gpu-b/source.tar.gz), unpacked in $HOME, not the copied tree.
# Everything goes under $OUT (default ./out):
#   gpu.txt          nvidia-smi, Warp's devices, what was staged (commit, uncommitted files)
#   tests.log        pytest's output;  cuda-tests.txt  its summary line, the device, the commit, the date
#   large.log        large_models.py's output;  large/cuda.json, large/cuda.md  its records
#   deform.log       deform_benchmark.py's output;  deform/results.json, deform/results.md  its records
#   profile/         profile-MODEL-VERTICES[-sync].txt, one per case
#   decimate.log     decimate_benchmark.py's output;  decimate/cuda.json, decimate/cuda.md  its records
# Environment: DEVICE (cuda:0), INPUT (warp), DECIMATORS (pymeshlab; pymeshlab,warp: the large cases with each),
# NO_CLEANUP (set: no clean-up rows), PROFILE_CASES, PROFILE_TIMEOUT (120 s a case), TESTS (the test paths, default tests: the whole suite), WORKERS (8; 0: no xdist), TESTS_TIMEOUT (300 s), LARGE_TIMEOUT (220 s), DEFORM_TIMEOUT (240 s), DECIMATE_TIMEOUT (400 s; each
# pytest is interrupted as by Ctrl-C and still writes its summary), COMMIT (where the tree
# has no .git).
set -u -o pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-out}
DEVICE=${DEVICE:-cuda:0}
WORKERS=${WORKERS:-8}
STASH=$HOME/stash
SITE=$HOME/warpcage-site      # Warp, pymeshlab, trimesh and this checkout's warpcage
EXTRA=$HOME/warpcage-extra    # models, wheels, the system libraries pymeshlab may lack
mkdir -p "$OUT"
what=" ${*:-all} "
wants() { [[ $what == *" $1 "* ]] || { [[ " tests large deform " == *" $1 "* ]] && [[ $what == *" all "* ]]; }; }  # all: tests, large, deform

if wants stash; then
    mkdir -p "$STASH" && cp .device/gpu-a/part.00 "$STASH"/ && ls -l "$STASH" && nvidia-smi -L
    exit
fi
# run the commit that was staged (.device/gpu-b/source.tar.gz), not the copied working tree
if [ -s .device/gpu-b/source.tar.gz ] && [ -z "${WARPCAGE_STAGED_SOURCE:-}" ]; then
    src=$HOME/warpcage-src
    rm -rf "$src" && mkdir -p "$src" && tar -xzf .device/gpu-b/source.tar.gz -C "$src" || exit 1
    ln -s "$PWD/.device" "$src/.device"
    OUT=$(realpath "$OUT") WARPCAGE_STAGED_SOURCE=1 exec bash "$src/scripts/gpu/run.sh" $what
fi
[ -s "$STASH/part.00" ] || { echo "no $STASH/part.00: run 'bash scripts/gpu/run.sh stash' with .device/gpu-a first" >&2; exit 2; }
[ -s .device/gpu-b/part.01 ] && [ -s .device/gpu-b/manifest ] || { echo "carry .device/gpu-b (scripts/gpu/stage.sh)" >&2; exit 2; }

# unpack: the payload is xz streams one after another, as the manifest lists them
tic=$(date +%s)
rm -rf "$SITE" "$EXTRA" && mkdir -p "$SITE" "$EXTRA"
cat "$STASH/part.00" .device/gpu-b/part.01 > "$HOME/payload"
unxz() { if command -v xz >/dev/null; then xz -dc; else python3 -c "import lzma, shutil, sys; shutil.copyfileobj(lzma.open(sys.stdin.buffer), sys.stdout.buffer)"; fi; }
offset=0
while read -r kind bytes; do
    case $kind in warp|pymeshlab) dest=$SITE ;; *) dest=$EXTRA ;; esac
    dd if="$HOME/payload" bs=1M iflag=skip_bytes,count_bytes skip="$offset" count="$bytes" status=none | unxz | tar -x -C "$dest" \
        || { echo "unpacking $kind failed" >&2; exit 1; }
    offset=$((offset + bytes))
done < .device/gpu-b/manifest
rm -f "$HOME/payload"
python3 -m pip install -q --no-index --no-deps --no-compile --target "$SITE" "$EXTRA"/wheels/*.whl || exit 1
# this checkout as the warpcage package (kernels/ is installed as warpcage.kernels)
cp -r warpcage "$SITE/warpcage" && rm -rf "$SITE/warpcage/kernels" && cp -r kernels "$SITE/warpcage/kernels"
if [ -d "$SITE/pmlsys" ]; then  # keep only the system libraries this machine lacks
    mv "$SITE/pmlsys" "$EXTRA/pmlsys"
    for f in "$EXTRA"/pmlsys/*; do ldconfig -p | grep -q "[[:space:]]$(basename "$f") (libc6,x86-64" && rm "$f"; done
    export LD_LIBRARY_PATH="$EXTRA/pmlsys${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
fi
# PYTHONSAFEPATH: not the working directory first on sys.path, where warpcage/ lacks its kernels
export PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}" PYTHONSAFEPATH=1 PYTHONUNBUFFERED=1 WARPCAGE_MODELS="$EXTRA/models"
export WARP_CACHE_PATH=$HOME/warp-cache
mkdir -p "$WARP_CACHE_PATH" && [ -s .device/gpu-b/kernels.tar.gz ] && tar -C "$WARP_CACHE_PATH" -xzf .device/gpu-b/kernels.tar.gz
commit=$(git rev-parse HEAD 2>/dev/null || true)
[ -n "$commit" ] || commit=${COMMIT:-$(sed -n 's/^commit //p' .device/gpu-b/source.txt 2>/dev/null)}
export WARPCAGE_GIT_COMMIT=$commit  # for the scripts' records, where the copied tree has no .git
echo "unpacked in $(( $(date +%s) - tic )) s"

{
    echo "== nvidia-smi"; nvidia-smi 2>&1
    echo "== Warp"
    python3 -c "
import warp as wp, warpcage
wp.init()
print('warp', wp.config.version, 'devices', [str(d) for d in wp.get_devices()], 'warpcage from', warpcage.__file__)
for d in wp.get_cuda_devices():
    print(d, d.name, f'sm_{d.arch}', f'{d.total_memory / 2**30:.1f} GiB')" 2>&1
    echo "== pymeshlab"; python3 -c "import pymeshlab; print(len(pymeshlab.filter_list()), 'filters loaded')" 2>&1
    echo "== staged from"; cat .device/gpu-b/source.txt 2>/dev/null
} > "$OUT/gpu.txt"
cat "$OUT/gpu.txt" | sed -n '/== Warp/,$p'
python3 -c "import warp as wp; wp.init(); wp.get_device('$DEVICE')" || { echo "Warp sees no device $DEVICE" >&2; exit 1; }
gpu=$(nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null | head -1)
have_pymeshlab=0; python3 -c "import pymeshlab" 2>/dev/null && have_pymeshlab=1

tests=0 large=0 deform=0 decimate=0
if wants tests; then
    xdist=()
    [ "$WORKERS" -gt 0 ] && python3 -c "import xdist" 2>/dev/null && xdist=(-n "$WORKERS")
    echo "tests on $DEVICE (${xdist[*]:-one process}) ..."
    tic=$(date +%s)
    WARPCAGE_TEST_DEVICE=$DEVICE timeout -s INT "${TESTS_TIMEOUT:-300}" \
        python3 -m pytest -q -ra --tb=short -p no:cacheprovider --durations=20 "${xdist[@]}" ${TESTS:-tests} > "$OUT/tests.log" 2>&1
    tests=$?
    seconds=$(( $(date +%s) - tic ))
    summary=$(grep -E '(passed|failed|errors?|skipped|deselected|no tests ran).* in [0-9.]+s' "$OUT/tests.log" | tail -1 | sed 's/^=* //; s/ =*$//')
    {
        echo "warpcage's test suite on $DEVICE: WARPCAGE_TEST_DEVICE=$DEVICE python -m pytest ${xdist[*]} ${TESTS:-tests}"
        echo "summary: ${summary:-none (pytest exit $tests; see the log)}"
        echo "device: $gpu (nvidia-smi)"
        echo "warp: $(python3 -c 'import warp; print(warp.__version__)'); python: $(python3 -c 'import platform; print(platform.python_version())'); pymeshlab: $([ $have_pymeshlab = 1 ] && echo staged || echo absent)"
        echo "commit: $commit$(grep -q '^changed ' .device/gpu-b/source.txt 2>/dev/null && echo ' with uncommitted changes in:' $(sed -n 's/^changed ...//p' .device/gpu-b/source.txt | tr '\n' ' '))"
        echo "date: $(date -u +%Y-%m-%dT%H:%M:%SZ); wall: $seconds s; pytest exit: $tests"
        grep -E '^(FAILED|ERROR) ' "$OUT/tests.log"
    } > "$OUT/cuda-tests.txt"
    cat "$OUT/cuda-tests.txt"
fi

if wants large; then
    if [ $have_pymeshlab = 1 ]; then
        echo "large models on $DEVICE ..."
        mkdir -p "$OUT/large"
        timeout "${LARGE_TIMEOUT:-220}" python3 scripts/large_models.py --device "$DEVICE" --input "${INPUT:-warp}" \
            --decimators "${DECIMATORS:-pymeshlab}" ${NO_CLEANUP:+--no-cleanup} --out "$OUT/large/cuda" > "$OUT/large.log" 2>&1
        large=$?
        tail -8 "$OUT/large.log"
    else
        echo "large models skipped: pymeshlab does not import here" | tee "$OUT/large.log"
    fi
fi
if wants deform; then
    echo "binding benchmark on $DEVICE ..."
    mkdir -p "$OUT/deform"
    timeout "${DEFORM_TIMEOUT:-240}" python3 scripts/deform_benchmark.py --device "$DEVICE" --out "$OUT/deform" > "$OUT/deform.log" 2>&1
    deform=$?
    tail -12 "$OUT/deform.log"
fi
if wants profile; then
    mkdir -p "$OUT/profile"
    for case in ${PROFILE_CASES:-igea_x16:10002 igea_x16:10002:sync igea_x4:10002}; do
        IFS=: read -r model vertices sync decimator <<< "$case"
        echo "profile $model $vertices ${sync:-} ${decimator:-auto} ..."
        timeout "${PROFILE_TIMEOUT:-120}" python3 scripts/profile_cage.py --model "$model" --vertices "$vertices" \
            --device "$DEVICE" ${sync:+--sync} --decimator "${decimator:-auto}" --out "$OUT/profile" 2>&1 | grep -E '^([a-z0-9_]+ \(|stages|start:)' || true
    done
fi
if wants decimate; then
    if [ $have_pymeshlab = 1 ]; then
        echo "decimation benchmark on $DEVICE ..."
        mkdir -p "$OUT/decimate"
        timeout "${DECIMATE_TIMEOUT:-400}" python3 scripts/decimate_benchmark.py --device "$DEVICE" \
            --out "$OUT/decimate/cuda" > "$OUT/decimate.log" 2>&1
        decimate=$?
        tail -8 "$OUT/decimate.log"
    else
        echo "decimation benchmark skipped: pymeshlab does not import here" | tee "$OUT/decimate.log"
    fi
fi
echo "tests: exit $tests; large: exit $large; deform: exit $deform; decimate: exit $decimate (details under $OUT)"
[ $tests -eq 0 ] && [ $large -eq 0 ] && [ $deform -eq 0 ] && [ $decimate -eq 0 ]
