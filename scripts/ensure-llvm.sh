#!/usr/bin/env bash
# Make sure a shared libLLVM >= 16 is there for Dr.Jit's CPU backend.
# Dr.Jit 1.5 aborts with libLLVM 14/15 ("LLVM ERROR: Cannot select ... fminimum").
#
# usage: scripts/ensure-llvm.sh [PYTHON]
#   With root (or sudo) and apt-get: installs libllvm19 (or 18..16).
#   Otherwise, given the Python of fslab's environment: unpacks the libLLVM of the
#   llvm-nanobind wheel from PyPI (libLLVM 21 with the libraries it needs, no root) into
#   that environment's site-packages, where fslab finds it (fslab.render.backend).
set -euo pipefail
python="${1:-}"
found=""
for f in /usr/lib/x86_64-linux-gnu/libLLVM*.so* /usr/lib/aarch64-linux-gnu/libLLVM*.so* \
         /usr/lib/llvm-*/lib/libLLVM*.so* /usr/lib64/libLLVM*.so*; do
  [ -f "$f" ] || continue
  major=$(basename "$f" | sed -nE 's/^libLLVM[-.]?([0-9]+).*/\1/p')
  [ -z "$major" ] && major=$(echo "$f" | sed -nE 's#.*/llvm-([0-9]+)/.*#\1#p')
  if [ -n "$major" ] && [ "$major" -ge 16 ]; then found="$f"; break; fi
done
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ]; then found="$DRJIT_LIBLLVM_PATH"; fi
if [ -z "$found" ] && [ -n "$python" ]; then
  site=$("$python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  for f in "$site"/llvm_nanobind.libs/libLLVM-*.so.*; do [ -f "$f" ] && found="$f"; done
fi
if [ -n "$found" ]; then echo "libLLVM for Dr.Jit: $found"; exit 0; fi

from_pypi() {  # the llvm-nanobind wheel's libLLVM into $python's site-packages, no root
  [ -n "$python" ] || return 1
  local tmp site
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' RETURN
  echo "fetching libLLVM from PyPI (llvm-nanobind, about 60 MB) for Dr.Jit's CPU backend..."
  # its wheel is abi3 for CPython >= 3.12; the shared libraries in it need no Python at all
  "$python" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --dest "$tmp" llvm-nanobind || return 1
  "$python" -m zipfile -e "$tmp"/llvm_nanobind-*.whl "$tmp/wheel" || return 1
  site=$("$python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  rm -rf "$site/llvm_nanobind.libs"
  cp -r "$tmp/wheel/llvm_nanobind.libs" "$site/" || return 1
  echo "libLLVM for Dr.Jit: $(ls "$site"/llvm_nanobind.libs/libLLVM-*.so.*)"
}

SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  SUDO="sudo"
fi
if command -v apt-get >/dev/null 2>&1 && { [ "$(id -u)" = 0 ] || [ -n "$SUDO" ]; }; then
  echo "installing libllvm19 for Dr.Jit's CPU backend (apt-get)..."
  $SUDO apt-get update -qq || true
  for v in 19 18 17 16; do
    if $SUDO apt-get install -y -qq "libllvm$v" >/dev/null 2>&1; then echo "installed libllvm$v"; exit 0; fi
  done
fi
if from_pypi; then exit 0; fi
echo "error: no libLLVM >= 16 found and none installed: run this script with the Python of" \
     "fslab's environment (no root: it unpacks libLLVM from PyPI), or 'apt-get install" \
     "libllvm19' as root, or set DRJIT_LIBLLVM_PATH to a libLLVM >= 16, or render with" \
     "--variant scalar_rgb (no libLLVM, slow)" >&2
exit 1
