# Sourced by the benchmark scripts: `timed NAME CMD...` runs CMD with stdout to
# $OUT/NAME.json and stderr to $OUT/NAME.log, and appends its exit status and wall time
# to $OUT/times.txt.
timed() {  # name, command...
  local name=$1; shift
  local t0=$(date +%s.%N)
  "$@" > "$OUT/$name.json" 2> "$OUT/$name.log"
  local rc=$?
  local t1=$(date +%s.%N)
  printf '%s rc=%d wall=%.1f s  %s\n' "$name" "$rc" "$(echo "$t1 - $t0" | bc)" "$*" | tee -a "$OUT/times.txt"
}
