#!/usr/bin/env bash
# The numerically sensitive tests (pytest marker `numerics`) under each OpenBLAS kernel numpy can
# pick for a CPU, one after the other: a result that depends on the kernel (a chaotic trajectory)
# fails here on this machine, not on a CI machine with another CPU. Not part of `make test`
# (about 4x the time of those tests). Needs `make build` first.
#
#   tests/kernel_matrix.sh                  # all four kernels
#   tests/kernel_matrix.sh Nehalem          # some of them
#   tests/kernel_matrix.sh -- -k report     # extra pytest arguments after --
#   REPORT=1 tests/kernel_matrix.sh         # also `pamcosim report strpp --markdown --seeds 1` per kernel into
#                                           # runs/kernel-matrix/KERNEL/ (the README's chaotic ranges)
set -uo pipefail
cd "$(dirname "$0")/.."
kernels=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do kernels+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
[ ${#kernels[@]} -eq 0 ] && kernels=(Haswell Sandybridge Nehalem Prescott)
python=.venv/bin/python
[ -x "$python" ] || { echo "kernel_matrix.sh: no .venv; run make build first" >&2; exit 2; }

failed=()
for kernel in "${kernels[@]}"; do
    echo "== OPENBLAS_CORETYPE=$kernel"
    # the kernel numpy really runs (OpenBLAS falls back silently on an unknown name)
    OPENBLAS_CORETYPE=$kernel "$python" -c 'import numpy, ctypes, glob, os
libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), "..", "numpy.libs", "libscipy_openblas*.so*"))
lib = ctypes.CDLL(libs[0]); lib.scipy_openblas_get_corename64_.restype = ctypes.c_char_p
print("   OpenBLAS reports its core as:", lib.scipy_openblas_get_corename64_().decode())' 2>/dev/null \
        || echo "   (could not ask OpenBLAS for its kernel)"
    if ! OPENBLAS_CORETYPE=$kernel "$python" -m pytest -q -p no:cacheprovider -m numerics "$@"; then
        failed+=("$kernel")
    fi
    if [ -n "${REPORT:-}" ]; then
        mkdir -p runs/kernel-matrix
        OPENBLAS_CORETYPE=$kernel .venv/bin/pamcosim report strpp --no-plots --markdown --seeds 1 \
            --out "runs/kernel-matrix/$kernel" > "runs/kernel-matrix/$kernel.md" || failed+=("$kernel report")
        echo "   report: runs/kernel-matrix/$kernel.md"
    fi
done
if [ ${#failed[@]} -gt 0 ]; then
    echo "kernel matrix: FAILED under ${failed[*]}"
    exit 1
fi
echo "kernel matrix: green under ${kernels[*]}"
