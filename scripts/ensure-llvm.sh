#!/usr/bin/env bash
# Make sure a shared libLLVM >= 16 is installed for Dr.Jit's CPU backend.
# Dr.Jit 1.5 aborts with libLLVM 14/15 ("LLVM ERROR: Cannot select ... fminimum").
set -euo pipefail
found=""
for f in /usr/lib/x86_64-linux-gnu/libLLVM*.so* /usr/lib/aarch64-linux-gnu/libLLVM*.so* \
         /usr/lib/llvm-*/lib/libLLVM*.so* /usr/lib64/libLLVM*.so*; do
  [ -f "$f" ] || continue
  major=$(basename "$f" | sed -nE 's/^libLLVM[-.]?([0-9]+).*/\1/p')
  [ -z "$major" ] && major=$(echo "$f" | sed -nE 's#.*/llvm-([0-9]+)/.*#\1#p')
  if [ -n "$major" ] && [ "$major" -ge 16 ]; then found="$f"; break; fi
done
if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ]; then found="$DRJIT_LIBLLVM_PATH"; fi
if [ -n "$found" ]; then echo "libLLVM for Dr.Jit: $found"; exit 0; fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "error: no libLLVM >= 16 found; install one (e.g. your distribution's llvm 19 package)" \
       "or set DRJIT_LIBLLVM_PATH to it" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "error: no libLLVM >= 16 found and not root: run 'apt-get install libllvm19' as root" >&2
    exit 1
  fi
fi
echo "installing libllvm19 for Dr.Jit's CPU backend (apt-get)..."
$SUDO apt-get update -qq
for v in 19 18 17 16; do
  if $SUDO apt-get install -y -qq "libllvm$v" >/dev/null 2>&1; then echo "installed libllvm$v"; exit 0; fi
done
echo "error: could not install libllvm19..16 with apt-get; install a libLLVM >= 16 and set" \
     "DRJIT_LIBLLVM_PATH" >&2
exit 1
