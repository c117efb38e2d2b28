#!/usr/bin/env bash
# The GPU targets this machine cannot judge (bench/skinning.py on llvmpipe: NO VERDICT), run on a
# GPU machine of the device tool (/work/.library/device) where a task is lent one. A script, never
# a test dependency. Two steps:
#
#   bench/gpu_device.sh prepare   here: what the device machine cannot fetch (it reaches no
#                                 registry) into .device/ (git-ignored): the wheels the bench needs
#                                 beyond the machine's numpy (moderngl and the glTF reader, at the
#                                 versions of requirements.lock, for its Python, 3.12; PYVER=3.x for
#                                 another), the GL loader packages its notes name, and the glTF
#                                 models from FIDELITY_ASSETS (../shared does not travel; .device
#                                 is never committed, as the models never are)
#   bench/gpu_device.sh run       there, through the device tool:
#                                   run(command="bash bench/gpu_device.sh run", carry=[".device"])
#                                 unpacks the loaders, installs the wheels beside the machine's own
#                                 packages, and runs bench/skinning.py with its JSON in $OUT (the
#                                 tool brings it back; elsewhere out/device). Its exit status is the
#                                 bench's: 1 on a MISS, now judged on a real GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=.device
LOADERS="libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2"
# bench/skinning.py's imports beyond numpy: moderngl, pygltflib for the glTF models, pydantic for
# the texture-format table
WHEELS="moderngl glcontext pygltflib dataclasses-json marshmallow typing-inspect mypy-extensions
typing-extensions packaging deprecated wrapt pydantic pydantic-core annotated-types typing-inspection"

pinned() {  # the version requirements.lock pins for a package (where it pins one per Python, the
            # first: all of these are pure Python but moderngl's, glcontext's, wrapt's, pydantic-core's)
    sed -n "s/^$1==\([^ ;]*\).*/\1/p" requirements.lock | head -1
}

prepare() {
    local py=${PYVER:-3.12}
    rm -rf "$DIR" && mkdir -p "$DIR/wheels" "$DIR/deb" /tmp/fidelity-apt/partial
    .venv/bin/python -m pip download --quiet --no-deps --only-binary :all: --implementation cp \
        --python-version "$py" --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 \
        --platform manylinux_2_28_x86_64 --platform manylinux1_x86_64 -d "$DIR/wheels" \
        $(for w in $WHEELS; do echo "$w==$(pinned "$w")"; done)
    local apt=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/fidelity-apt)
    apt-get "${apt[@]}" update -qq
    (cd "$DIR/deb" && apt-get "${apt[@]}" download $LOADERS >/dev/null)
    local assets=${FIDELITY_ASSETS:-../shared/assets}
    mkdir -p "$DIR/assets" && cp -r "$assets/gltf" "$assets/ATTRIBUTION.md" "$DIR/assets/"
    echo "prepared $DIR: $(ls "$DIR/wheels" | tr '\n' ' ')and $(ls "$DIR/deb" | wc -l) loader packages" \
         "($(du -sh "$DIR" | cut -f1))"
}

run() {
    [ -d "$DIR/wheels" ] || { echo "gpu_device.sh: no $DIR/wheels: run 'bench/gpu_device.sh prepare' here first" >&2; exit 2; }
    if [ -d "$DIR/deb" ] && [ -n "$(ls "$DIR/deb")" ] && [ "$(id -u)" = 0 ]; then
        for f in "$DIR"/deb/*.deb; do dpkg -x "$f" /; done
        ldconfig
    fi
    local vendor=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
    [ -f "$vendor" ] && export __EGL_VENDOR_LIBRARY_FILENAMES=$vendor
    local py=${PYTHON:-python3} deps=/tmp/fidelity-device-deps
    "$py" -m pip install --quiet --no-index --no-deps --target "$deps" "$DIR"/wheels/*.whl
    export PYTHONPATH=$deps${PYTHONPATH:+:$PYTHONPATH} FIDELITY_ASSETS=$PWD/$DIR/assets
    local out=${OUT:-out/device}
    mkdir -p "$out"
    "$py" bench/skinning.py --json "$out/skinning.json"
}

case "${1:-}" in
    prepare) prepare ;;
    run) run ;;
    *) echo "usage: bench/gpu_device.sh prepare|run  (see the comment at its top)" >&2; exit 2 ;;
esac
