#!/usr/bin/env bash
# Refreshes the vendored uPlot (third_party/uplot) from the npm registry: the minified script, its
# stylesheet and its licence, at the version given (default: the one in third_party/uplot/VERSION).
# Checks the tarball against the registry's integrity hash before anything is replaced.
#   scripts/update-uplot.sh [VERSION]
set -euo pipefail
cd "$(dirname "$0")/.."
dest=third_party/uplot
version=${1:-$(cat "$dest/VERSION")}
command -v npm >/dev/null || { echo "update-uplot: npm is needed (Debian: apt-get install npm)" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "update-uplot: fetching uplot@$version"
tarball=$(cd "$work" && npm pack --silent "uplot@$version")
integrity=$(npm view "uplot@$version" dist.integrity)
actual="sha512-$(openssl dgst -sha512 -binary "$work/$tarball" | base64 -w0)"
if [ "$integrity" != "$actual" ]; then
  echo "update-uplot: $tarball does not match the registry's integrity ($integrity, got $actual)" >&2
  exit 1
fi
tar -xzf "$work/$tarball" -C "$work"
if grep -qi '</script' "$work/package/dist/uPlot.iife.min.js"; then
  echo "update-uplot: the script contains </script and cannot be inlined as it is" >&2
  exit 1
fi
cp "$work/package/dist/uPlot.iife.min.js" "$work/package/dist/uPlot.min.css" "$work/package/LICENSE" "$dest/"
echo "$version" > "$dest/VERSION"
echo "$integrity" > "$dest/INTEGRITY"
echo "update-uplot: $dest now holds uPlot $version; rebuild, then run the report's browser test (ctest -R Report)"
