#!/usr/bin/env bash
# The device machine takes the tracked tree plus carried paths, 64 MiB in all; the tree is ~48 MiB,
# 30 of them benchmarks/results (stored diagnoses), which no device job reads. `slim` takes that folder
# out of the index (the files stay on disk) and ignores it, so it does not travel; `restore` puts the
# index back exactly (nothing is committed in between). Usage, here:
#   bash scripts/device_tree.sh slim && <device calls, carry .whl> ; bash scripts/device_tree.sh restore
set -eu
cd "$(git rev-parse --show-toplevel)"
ex=.git/info/exclude
case ${1:?slim or restore} in
  slim)    git diff --cached --quiet -- benchmarks/results || { echo "benchmarks/results has staged changes: commit them first"; exit 1; }
           git rm -r --cached -q benchmarks/results
           grep -qx '/benchmarks/results/' $ex || echo '/benchmarks/results/' >> $ex
           git ls-files -z | xargs -0 du -cb | tail -1 | awk '{printf "tracked tree now %.1f MiB\n", $1 / 2^20}' ;;
  restore) git reset -q -- benchmarks/results
           sed -i '\#^/benchmarks/results/$#d' $ex
           git status --short -- benchmarks/results | head -3 ;;
  *)       echo "usage: $0 slim|restore"; exit 2 ;;
esac
