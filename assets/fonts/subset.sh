#!/bin/sh
# Makes DejaVuSans-subset.ttf, the font the plots embed (src/plot.rs), from DejaVu Sans 2.37
# (Debian's fonts-dejavu-core): Latin-1, Latin Extended-A, Greek and the punctuation and math
# signs plot labels use, without hinting (the rasterizer ignores it), with the legacy kern table
# (the one the rasterizer reads), and the box of .notdef for characters outside the subset.
# 60 kB instead of the full font's 760 kB.
# Needs fonttools (pip install fonttools); the build never runs this.
set -eu
cd "$(dirname "$0")"
pyftsubset "${1:-/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf}" \
  --unicodes="U+0020-007E,U+00A0-017F,U+0370-03FF,U+2010-2027,U+2030,U+2070-209F,U+2190-2193,U+2202,U+2206,U+2211,U+2212,U+221A,U+221E,U+2248,U+2260,U+2264,U+2265" \
  --no-hinting --legacy-kern --layout-features='' --notdef-outline \
  --drop-tables+=MATH,GSUB,GPOS,GDEF,FFTM \
  --output-file=DejaVuSans-subset.ttf
