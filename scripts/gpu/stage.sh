#!/usr/bin/env bash
# Stage everything a CUDA run of warpcage needs, for a GPU machine without network access whose
# copies of the working tree are limited in size (64 MiB a copy, the tree included). That machine
# has Python 3.12, CUDA, numpy, pytest and hypothesis, but no warp-lang, trimesh or pymeshlab.
#
# Run here, from anywhere in the checkout, with warp and warpcage importable (the project's venv):
#     bash scripts/gpu/stage.sh
# It leaves, in the git-ignored .device/ folder:
#   gpu-a/part.00                 first half of the payload (first copy)
#   gpu-b/part.01, manifest       second half, and the payload's streams with their sizes
#   gpu-b/kernels.tar.gz           the CUDA kernels compiled here for sm_90 (scripts/gpu/prebuild_kernels.py)
#   gpu-b/source.txt              the commit the staged tree was made from
#   gpu-b/source.tar.gz           that commit's files (git archive): what run.sh runs
# The payload is xz streams one after another: Warp (without its CPU compiler, tests and examples;
# the GPU run is CUDA only), pymeshlab reduced to what quadric edge collapse, the hull, the audit's self-intersection
# selection and the tests' Hausdorff distance load (four of its ~60 plugins, the libraries they load, and the system
# libraries they need that a bare machine may lack), the test models, and the wheels of trimesh,
# fast-simplification and psutil.
# Then, on the GPU machine, two copies back to back (see docs/performance.md, "Running on a GPU"):
#   1. carry .device/gpu-a:   bash scripts/gpu/run.sh stash
#   2. carry .device/gpu-b:   bash scripts/gpu/run.sh
#
# Environment: WARP_VERSION (default: the installed warp's), PYMESHLAB_VERSION (the installed
# pymeshlab's), GPU_PYTHON (3.12), CUDA_ARCH (90), WARPCAGE_MODELS (../shared/models),
# LIMIT_MIB (64, the size of one copy), NO_PYMESHLAB=1 (leave pymeshlab out: the GPU run then skips
# what needs it). Downloads (pip, once per version) are cached in .device/.
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
PYTHON=${PYTHON:-python}
WARP_VERSION=${WARP_VERSION:-$($PYTHON -c 'import warp, sys; sys.stdout.write(warp.__version__)')}
PYMESHLAB_VERSION=${PYMESHLAB_VERSION:-$($PYTHON -c 'from importlib.metadata import version; print(version("pymeshlab"))' 2>/dev/null || true)}
GPU_PYTHON=${GPU_PYTHON:-3.12}
CUDA_ARCH=${CUDA_ARCH:-90}
MODELS=${WARPCAGE_MODELS:-$root/../shared/models}
LIMIT_MIB=${LIMIT_MIB:-64}
MARGIN_MIB=${MARGIN_MIB:-2}  # room for the tree to grow between staging and copying
D=.device
mkdir -p $D/stage $D/gpu-a $D/gpu-b
git check-ignore -q $D || { echo "$D/ is not ignored by git here; add /$D/ to .gitignore" >&2; exit 2; }
pyver=${GPU_PYTHON/./}
download() {  # a wheel for the GPU machine's Python into $D/stage/whl
    $PYTHON -m pip download -q --no-deps --only-binary=:all: --python-version "$GPU_PYTHON" --implementation cp \
        --platform manylinux_2_28_x86_64 --platform manylinux_2_31_x86_64 --platform manylinux_2_35_x86_64 \
        --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d $D/stage/whl "$1"
}
xz_tar() { tar -C "$1" -cf - . | xz -T2 -9 > "$2"; }

# 1. Warp: the wheel unpacked without warp-clang.so (the CPU compiler), its tests and examples
warp_stream=$D/stage/warp-$WARP_VERSION.tar.xz
if [ ! -s "$warp_stream" ]; then
    if [ "$(cat $D/warp-version 2>/dev/null)" = "$WARP_VERSION" ] && [ -s $D/warp-a/part.00 ] && [ -s $D/warp-b/part.01 ]; then
        cat $D/warp-a/part.00 $D/warp-b/part.01 > "$warp_stream"  # made by an earlier stage-warp.sh
    else
        echo "staging warp-lang $WARP_VERSION ..."
        download "warp-lang==$WARP_VERSION"
        rm -rf $D/stage/warp && mkdir -p $D/stage/warp
        (cd $D/stage/warp && $PYTHON -m zipfile -e "$root"/$D/stage/whl/warp_lang-$WARP_VERSION-*.whl .)
        rm -rf $D/stage/warp/warp/bin/warp-clang.so $D/stage/warp/warp/tests $D/stage/warp/warp/examples
        xz_tar $D/stage/warp "$warp_stream.tmp" && mv "$warp_stream.tmp" "$warp_stream" && rm -rf $D/stage/warp
    fi
fi

# 2. pymeshlab: the extension, the four plugins warpcage and its tests use and the libraries they load
pml_stream=$D/stage/pymeshlab-$PYMESHLAB_VERSION-cp$pyver.tar.xz
if [ -z "${NO_PYMESHLAB:-}" ] && [ -n "$PYMESHLAB_VERSION" ] && [ ! -s "$pml_stream" ]; then
    echo "staging pymeshlab $PYMESHLAB_VERSION for Python $GPU_PYTHON ..."
    ls $D/stage/whl/pymeshlab-$PYMESHLAB_VERSION-cp$pyver-*.whl >/dev/null 2>&1 || download "pymeshlab==$PYMESHLAB_VERSION"
    tmp=$D/stage/pml && rm -rf $tmp && mkdir -p $tmp/wheel $tmp/out/pymeshlab/lib/plugins $tmp/out/pmlsys
    (cd $tmp/wheel && $PYTHON -m zipfile -e "$root"/$D/stage/whl/pymeshlab-$PYMESHLAB_VERSION-cp$pyver-*.whl .)
    src=$(dirname "$(find $tmp/wheel -name '__init__.py' -path '*/pymeshlab/__init__.py' | head -1)")
    dst=$tmp/out/pymeshlab
    cp "$src"/*.py "$src"/keys.txt "$src"/pmeshlab.cpython-*.so "$dst"/
    # filter_meshing: meshing_decimation_quadric_edge_collapse and the hull's isotropic remeshing;
    # filter_select: the audit's compute_selection_by_self_intersections_per_face; filter_qhull: the
    # hull start's generate_convex_hull; filter_sampling: get_hausdorff_distance (tests)
    for plugin in meshing select qhull sampling; do cp "$src"/lib/plugins/libfilter_$plugin.so "$dst"/lib/plugins/; done
    $PYTHON - "$src" "$dst" <<'PY'
import os, re, shutil, subprocess, sys
src, dst = sys.argv[1:]
lib = os.path.join(src, "lib")
libc = {"libc.so.6", "libm.so.6", "libstdc++.so.6", "libgcc_s.so.1", "ld-linux-x86-64.so.2", "libpthread.so.0",
        "libdl.so.2", "librt.so.1", "libz.so.1", "libresolv.so.2"}
def needed(path):
    return re.findall(r"NEEDED.*\[(.+?)\]", subprocess.run(["readelf", "-d", path], capture_output=True, text=True).stdout)
todo = [os.path.join(dst, n) for n in os.listdir(dst) if n.endswith(".so")]
todo += [os.path.join(dst, "lib", "plugins", n) for n in os.listdir(os.path.join(dst, "lib", "plugins"))]
bundled, system = set(), set()
while todo:
    for name in needed(todo.pop()):
        if name in libc or name in bundled or name in system:
            continue
        if os.path.exists(os.path.join(lib, name)):
            bundled.add(name)
            shutil.copy(os.path.join(lib, name), os.path.join(dst, "lib", name))
            todo.append(os.path.join(lib, name))
        else:
            system.add(name)
# the system libraries (libGL and its X11 stack here) go to pmlsys/, with what they need in turn;
# the run side keeps only those the GPU machine lacks
sysdir = os.path.join(os.path.dirname(dst), "pmlsys")
cache = dict(re.findall(r"^\s*(\S+) \(libc6,x86-64[^)]*\) => (\S+)", subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout, re.M))
todo = sorted(system)
while todo:
    name = todo.pop()
    if name not in cache:
        sys.exit(f"pymeshlab needs {name}, which this machine does not have")
    shutil.copy(os.path.realpath(cache[name]), os.path.join(sysdir, name))
    for dep in needed(os.path.join(sysdir, name)):
        if dep not in libc and dep not in system:
            system.add(dep)
            todo.append(dep)
size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(os.path.dirname(dst)) for f in fs)
print(f"pymeshlab: {len(bundled)} bundled and {len(system)} system libraries, {size / 2**20:.0f} MiB unpacked")
PY
    xz_tar $tmp/out "$pml_stream.tmp" && mv "$pml_stream.tmp" "$pml_stream" && rm -rf $tmp
fi

# 3. the test models, trimesh, fast-simplification and psutil
[ -f "$MODELS/manifest.json" ] || { echo "no models at $MODELS (set WARPCAGE_MODELS)" >&2; exit 2; }
rm -rf $D/stage/extra && mkdir -p $D/stage/extra/models $D/stage/extra/wheels
cp "$MODELS"/* $D/stage/extra/models/ 2>/dev/null || true
for name in trimesh fast-simplification psutil; do  # the versions installed here (fast-simplification: optional; psutil: the binding benchmark)
    version=$($PYTHON -c "from importlib.metadata import version; print(version('$name'))" 2>/dev/null) || continue
    file=${name//-/_}
    ls $D/stage/whl/$file-$version-*.whl >/dev/null 2>&1 || download "$name==$version"
    cp $D/stage/whl/$file-$version-*.whl $D/stage/extra/wheels/
done
extra_stream=$D/stage/extra.tar.xz
xz_tar $D/stage/extra "$extra_stream" && rm -rf $D/stage/extra

# 4. CUDA kernels compiled here (NVRTC runs without a GPU); only the current source's modules travel
echo "compiling the kernels for sm_$CUDA_ARCH (minutes the first time; cached in $D/kernel-cache) ..."
$PYTHON scripts/gpu/prebuild_kernels.py $D/kernel-cache --arch "$CUDA_ARCH" --list $D/stage/kernels.txt
rm -f $D/gpu-b/kernels.tar; tar -C $D/kernel-cache -czf $D/gpu-b/kernels.tar.gz -T $D/stage/kernels.txt

# 5. the payload, split so that each copy (its half, plus the working tree) fits
streams=("$warp_stream")
[ -z "${NO_PYMESHLAB:-}" ] && [ -s "$pml_stream" ] && streams+=("$pml_stream")
streams+=("$extra_stream")
: > $D/gpu-b/manifest
for s in "${streams[@]}"; do
    kind=$(basename "$s" | sed 's/-.*//; s/\.tar\.xz$//')
    echo "$kind $(stat -c %s "$s")" >> $D/gpu-b/manifest
done
cat "${streams[@]}" > $D/stage/payload
mib=$((1024 * 1024))
tree=$(git ls-files -z -co --exclude-standard | xargs -0 stat -c %s 2>/dev/null | awk '{s += $1} END {print s + 0}')
archive=$((4 * mib))  # the committed tree's archive, made below, travels in gpu-b (its true size is checked at the end)
payload=$(stat -c %s $D/stage/payload)
kernels=$(stat -c %s $D/gpu-b/kernels.tar.gz)
first=$(( (payload + kernels + archive + 1) / 2 ))  # two copies of about the same size
room=$(( (LIMIT_MIB - MARGIN_MIB) * mib - tree ))
[ $first -le $room ] || first=$room
rm -f $D/gpu-a/* $D/gpu-b/part.*
head -c $first $D/stage/payload > $D/gpu-a/part.00
tail -c +$((first + 1)) $D/stage/payload > $D/gpu-b/part.01
rm $D/stage/payload
cp $D/gpu-b/manifest $D/gpu-a/manifest
# the committed tree itself: run.sh tests exactly this commit, whatever else the copied tree holds
git archive --format=tar HEAD | gzip -9 > $D/gpu-b/source.tar.gz
{ echo "commit $(git rev-parse HEAD)"; echo "staged $(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "source: the committed tree (git archive HEAD); uncommitted changes are not run"; } > $D/gpu-b/source.txt
a=$(du -cb $D/gpu-a | tail -1 | cut -f1); b=$(du -cb $D/gpu-b | tail -1 | cut -f1)
awk -v t=$tree -v a=$a -v b=$b -v m=$mib -v l=$LIMIT_MIB 'BEGIN {
    printf "working tree %.1f MiB; first copy %.1f MiB, second %.1f MiB (limit %d MiB each)\n", t / m, (a + t) / m, (b + t) / m, l }'
[ $((b + tree)) -le $(( (LIMIT_MIB - MARGIN_MIB) * mib )) ] || { echo "the second copy is over the limit" >&2; exit 1; }
echo "then, on the GPU machine: 1. carry .device/gpu-a: bash scripts/gpu/run.sh stash   2. carry .device/gpu-b: bash scripts/gpu/run.sh"
