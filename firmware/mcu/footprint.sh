#!/bin/sh
# Flash/RAM footprint of the ROSFuse library and demo for one MCU target, and the checks behind
# `make mcu`: the library holds no static RAM, references no allocator and the linked program pulls
# in none (no malloc, no sbrk), every library stack frame is within the budget (compile time,
# -Wstack-usage), and the demo's static RAM is within RAM_BUDGET.
#   footprint.sh TARGET SIZE NM LIB_OBJ ELF RAM_BUDGET STACK_RESERVED SU_FILE [MAP_FILE]
set -eu
target=$1 size=$2 nm=$3 lib=$4 elf=$5 budget=$6 stack=$7 su=$8 map=${9:-}
fail=0

sect() { # sum of the sizes of sections matching $2 in `size -A` of $1
  "$size" -A "$1" | awk -v re="$2" '$1 ~ re { s += $2 } END { print s + 0 }'
}
lib_text=$(sect "$lib" '^\.(text|rodata|progmem)')
lib_const=$(sect "$lib" '^\.rodata')
lib_ram=$(sect "$lib" '^\.(data|bss)')
elf_text=$(sect "$elf" '^\.(text|rodata|ARM\.exidx|isr_vector)')
elf_data=$(sect "$elf" '^\.data')
elf_bss=$(sect "$elf" '^\.bss')
symsize() { # size of the static object named $1 in the program
  hex=$("$nm" -S --defined-only "$elf" | awk -v n="$1" '$4 == n { print $2; exit }')
  echo $((0x${hex:-0}))
}
ctx_size=$(symsize ctx)
msg_size=$(symsize relays)
frame=$(awk -F'\t' '{ if ($2 + 0 > m) { m = $2 + 0; f = $1 } } END { sub(/.*:/, "", f); print m " (" f ")" }' "$su")

echo "$target footprint (bytes):"
echo "  library  rosfuse.o        flash $lib_text (constants $lib_const; AVR copies them to RAM)  static RAM $lib_ram  largest stack frame $frame"
echo "  library  per instance     rosfuse_t $ctx_size  rosfuse_message_t $msg_size"
echo "  demo     rosfuse_demo.elf flash $((elf_text + elf_data))  RAM data+bss $((elf_data + elf_bss)) (budget $budget) + stack $stack"
echo "  undefined symbols of rosfuse.o: $("$nm" -u "$lib" | awk '{ printf "%s ", $2 }')"

if [ "$lib_ram" -ne 0 ]; then
  echo "FAIL: the library has $lib_ram bytes of static RAM (.data/.bss); it must keep state in caller-owned structs"
  fail=1
fi
alloc='^(malloc|_malloc_r|calloc|_calloc_r|realloc|_realloc_r|free|_free_r|_sbrk|_sbrk_r|sbrk|__brkval|__malloc_heap_start)$'
if "$nm" -u "$lib" | awk '{ print $2 }' | grep -Eq "$alloc"; then
  echo "FAIL: rosfuse.o references an allocator"
  fail=1
fi
if "$nm" "$elf" | awk '{ print $NF }' | grep -Eq "$alloc"; then
  echo "FAIL: the linked program contains heap code: $("$nm" "$elf" | awk '{ print $NF }' | grep -E "$alloc" | tr '\n' ' ')"
  if [ -n "$map" ] && [ -f "$map" ]; then
    echo "  pulled in by (link map: member, then the file and symbol that needed it):"
    grep -B1 -E '\((_?malloc|_malloc_r|_calloc_r|_sbrk_r|_sbrk)\)$' "$map" | sed 's/^ */    /' || true
  fi
  fail=1
fi
if [ $((elf_data + elf_bss)) -gt "$budget" ]; then
  echo "FAIL: the demo needs $((elf_data + elf_bss)) bytes of static RAM, over the budget of $budget"
  fail=1
fi
[ $fail -eq 0 ] && echo "  checks: no heap, library static RAM 0, demo RAM within budget: ok"
exit $fail
