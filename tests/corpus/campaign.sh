#!/bin/bash
# Bad-input campaign against the release binary. Each case: name, expected
# (refuse NEEDLE | ok), command. Verdicts: clear (rc 1, message has the file
# and the needle), vague (rc 1, needle missing), silent (rc 0 where a refusal
# was due), correct (rc 0 where expected), panic (rc 101/134/signal), hang (> 60 s).
# Run from anywhere: ./tests/corpus/campaign.sh (after cargo build --release);
# docs/stability.md lists the cases and the last count.
R=$(cd "$(dirname "$0")/../.." && pwd)
G=${G:-$R/target/release/granflow}
W=$(mktemp -d); cd $W
C=$R/scenes/couette.toml; H=$R/scenes/verify/head-on.toml
sub() { sed "$2" "$1" > "$3"; }
# a small Couette run for the measure cases
python3 - "$C" <<'PY'
import sys
s=open(sys.argv[1]).read(); head=s[:s.index('[[protocol]]')].replace('count = 450','count = 100')
prot='[[protocol]]\nkind = "settle"\nduration = 0.02\n\n[[protocol]]\nkind = "hold"\nduration = 0.05\ndelta = 0.2\ndump_every = 50\n'
open('small.toml','w').write(head+prot)
open('small40.toml','w').write((head+prot).replace('p_ext = 20.0','p_ext = 40.0'))
open('small-long.toml','w').write((head+prot).replace('duration = 0.05','duration = 0.06'))
PY
$G run small.toml --out run --quiet >/dev/null 2>&1
copyrun() { rm -rf $1; cp -r run $1; }
declare -A V
n=0
case_() { # name expect needle cmd...
  local name=$1 exp=$2 needle=$3; shift 3; n=$((n+1))
  local out rc; out=$(timeout 60 bash -c "$*" 2>&1); rc=$?
  local v
  if [ $rc -eq 124 ]; then v=hang
  elif [ $rc -ge 100 ]; then v=panic
  elif [ $rc -eq 0 ]; then [ "$exp" = ok ] && v=correct || v=silent
  elif [ "$exp" = ok ]; then v=vague-or-wrong-refusal
  elif echo "$out" | grep -qF -- "$needle"; then v=clear
  else v=vague; fi
  V[$v]=$((${V[$v]:-0}+1))
  printf '%-44s %-8s rc=%-3s %s\n' "$name" "$v" "$rc" "$(echo "$out" | grep -m1 -E 'Error|error' | cut -c1-110)"
}
sub $C 's/drive_y = { mode = "fixed" }/drive_y = { mode = "fixed", value = 3.0 }/' fixed.toml
case_ fixed-drive-extra-key refuse "unknown field \`value\`" $G check fixed.toml
sub $C 's/^width = 0.2/width = 0.2\nplacement = "rand"/' place.toml
case_ placement-typo refuse "\`lattice\` or \`random\`" $G check place.toml
sub $C 's/kind = "ramp"/kind = "rmp"/' kind.toml
case_ stage-kind-typo refuse "\`ramp\`" $G check kind.toml
sub $H 's/\[contact\]/[output]\ncontact_values = "singel"\n[contact]/' cv.toml
case_ contact-values-typo refuse "\`single\`" $G check cv.toml
sub $H 's/\[contact\]/[contact]\nmodel = "hooke"/' model.toml
case_ contact-model-typo refuse "liggghts-hooke" $G check model.toml
sub $C 's/^count = 450/count = 100000/' crowd.toml
case_ check-crowded refuse "do not fit" $G check crowd.toml
sub $C 's/^count = 450/count = 1200\nplacement = "random"/' rnd.toml
case_ check-random-cannot-place refuse "could not place" $G check rnd.toml
sub $H 's/ly = 10.0/ly = 0.5/; s/^y = 5.0/y = 0.25/' tall.toml
case_ listed-grain-taller-than-box refuse "radius 0.5" $G check tall.toml
sub $H 's/ly = 10.0/ly = 0.5/' ly.toml
case_ listed-centre-outside refuse "the centre y = 5" $G check ly.toml
sub $H 's/\[contact\]/[walls]\nylo = 0.0\n[contact]/; 0,/^y = 5.0/s//y = 0.2/' wall.toml
case_ listed-deep-in-wall refuse "into the wall" "$G run wall.toml --quiet --out wallout; rc=\$?; test -e wallout && exit 0; exit \$rc"
printf 'extends = "nope.toml"\n' > ext.toml
case_ missing-extends refuse "extends = \"nope.toml\"" $G check ext.toml
case_ steps-negative refuse "positive integer" $G run $H --steps -1 --out o1
case_ steps-zero refuse "positive integer" $G run $H --steps 0 --out o1
case_ threads-zero refuse "positive integer" $G --threads 0 check $H
sub $H 's/dt = 1e-4/dt = 1e-300/' dt.toml
case_ dt-1e-300-short refuse "e299 steps" "$G check dt.toml 2>&1 | awk 'length > 400 {exit 1}' && $G check dt.toml"
case_ backtrace-env refuse "box.lx" "RUST_BACKTRACE=1 $G check $R/tests/corpus/empty.toml 2>&1 | grep -q 'stack backtrace' && exit 0; sed 's/lx = 10.0/lx = -1.0/' $H > neg.toml; RUST_BACKTRACE=1 $G check neg.toml 2>&1 | grep -q backtrace && exit 0; RUST_BACKTRACE=1 $G check neg.toml"
$G run $H --quiet --checkpoint-every 100 --abort-at-step 300 --out cut >/dev/null 2>&1
case_ new-run-over-interrupted refuse "--resume" $G run $H --quiet --out cut
case_ force-over-interrupted ok "" $G run $H --quiet --force --out cut2 
case_ data-out-dev-null refuse "character device" $G data $H --out /dev/null
ln -sf $W/target.txt link
case_ data-out-symlink refuse "symbolic link" $G data $H --out link
mkdir -p adir
case_ data-out-directory refuse "a directory" $G data $H --out adir
touch afile
case_ deck-out-file refuse "not a directory" $G deck $H --out afile
case_ measure-out-symlink refuse "symbolic link" $G measure run --out link
mkdir -p empty
case_ measure-empty-dir refuse "no dumps here" $G measure empty
$G run $H --quiet --checkpoint-every 100 --abort-at-step 300 --out cut3 >/dev/null 2>&1
case_ measure-interrupted refuse "--resume" $G measure cut3
case_ measure-p40 refuse "p_ext" $G measure run --scene small40.toml
case_ measure-head-on refuse "differs" $G measure run --scene $H
copyrun norec; rm norec/scene.toml norec/protocol.json
case_ measure-other-scene-dumps refuse "200 grains" $G measure norec --scene $H
copyrun proto; rm proto/scene.toml
case_ measure-other-protocol refuse "protocol.json" $G measure proto --scene small-long.toml
copyrun nan; sed -i '10s/^\([^ ]* [^ ]* \)[^ ]*/\1nan/' nan/grains.dump
case_ measure-nan refuse "non-finite" $G measure nan
copyrun inf; sed -i '12s/^\([^ ]* [^ ]* [^ ]* \)[^ ]*/\1inf/' inf/grains.dump
case_ measure-inf refuse "non-finite" $G measure inf
for p in "x vx" "y vy" "radius mass" "x y" "type id"; do set -- $p
  copyrun sw; sed -i "/^ITEM: ATOMS/{s/ $1 / @A@ /; s/ $2 / $1 /; s/ @A@ / $2 /}" sw/grains.dump
  case_ "measure-swap-$1-$2" refuse "columns swapped" $G measure sw
done
copyrun row; sed -i '209d' row/grains.dump
case_ measure-missing-row refuse "fewer than the 200" $G measure row
case_ layer-d-inf refuse "finite" $G theory layer --p-ext 50 --v 5 --d inf --out lay
case_ layer-d-tiny refuse "grid cells" $G theory layer --p-ext 50 --v 5 --d 1e-12 --out lay
case_ layer-n-huge refuse "limit" $G theory layer --p-ext 50 --v 5 --d 5 --n 3000000000 --out lay
case_ layer-n-1e7 refuse "limit" $G theory layer --p-ext 50 --v 5 --d 5 --n 10000000 --out lay
case_ layer-no-dir-left refuse "finite" "$G theory layer --p-ext 50 --v 5 --d inf --out lay2; rc=\$?; test -e lay2 && exit 0; exit \$rc"
sub $C 's/^count = 450/count = 3000000/; s/^lx = 50.0/lx = 3000.0/; s/^ly = 18.0/ly = 2000.0/' huge.toml
case_ huge-scene-700MB refuse "MiB of engine state" "ulimit -v 700000; $G run huge.toml --quiet --out hugeout"
case_ run-ok ok "" $G run $H --quiet --out okrun
case_ measure-ok ok "" $G measure run
echo; echo "cases: $n"; for k in "${!V[@]}"; do echo "$k: ${V[$k]}"; done | sort
rm -rf $W
