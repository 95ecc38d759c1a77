#!/usr/bin/env bash
# Regenerates the results of docs/campaigns.md (about 10 min on a quiet 2-core machine, plus the map): the
# certificate of R = -5000 over 45..125 kg with the paper's uncertainty, its Monte Carlo campaign and
# verdict, and the stability map figure (most of its time is the Zames-Falb tests, minutes each).
set -euo pipefail
cd "$(dirname "$0")/.."
Q=.venv/bin/qcar
mkdir -p out
test -f out/lab.key || $Q keygen --out out/lab
# friction-free (the paper's Section 7), so signed for a rig whose gate file takes that (the default gate requires
# the friction screening)
cp rig/testrig.toml out/paper.toml
printf 'weaker_than_defaults = true\n[minimum]\nfriction = "none"\n' > out/paper.gate.toml
$Q certify --controller velocity:-5000 --mass 45:125 --param-unc 0.4 --input-unc 0.2 --friction off --rig out/paper.toml --key out/lab.key --out out/cert_R5000.json
rm -rf out/mc_R5000
$Q campaign run rig/campaigns/velocity_5000.toml --certificate out/cert_R5000.json --trust out/lab.pub --out out/mc_R5000
$Q campaign report out/mc_R5000 --trust out/lab.pub
$Q campaign map --mass 45:125:10 --out docs/figures/stability_map.png   # about an hour: the Zames-Falb tests
