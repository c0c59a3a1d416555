# ROSFuse MCU library: host build, unit tests and fuzzing. Output goes to build/ (gitignored).
#   make test   unit tests (gcc, plus an ASan/UBSan run and a no-malloc check); non-zero on failure
#   make host   build/rosfuse_host, the host program that plays the MCU (tests, benchmarks)
#   make fuzz   libFuzzer run of the parser for FUZZ_SECONDS (needs clang)
#   make mcu    library + demo firmware for the Cortex-M4F (Teensy 3.6 core), bare metal for QEMU's
#               mps2-an386: build/cortex-m4/rosfuse_demo.elf; prints the footprint and fails on heap
#               use or a RAM budget overrun (needs gcc-arm-none-eabi, libnewlib-arm-none-eabi)
#   make mcu-unit  the unit tests for the Cortex-M4F (run under QEMU by qemu-test)
#   make mcu-avr  the same for the ATmega2560 (Arduino Mega), build/atmega2560/rosfuse_demo.elf, plus
#               build/simavr_pty (simavr with USART0 on a pty; needs gcc-avr avr-libc libsimavr-dev)
#   make qemu-test  runs tests/rosfuse/test_rosfuse_qemu.py from the repository root: boots the
#               demo ELFs in qemu-system-arm and simavr, UART on a pty, drives them from the host,
#               and runs the unit tests on the Cortex-M4F (needs qemu-system-arm; the AVR part
#               skips without avr-gcc and simavr, fails in CI)
#   make clean
CC       ?= gcc
CLANG    ?= clang
CXX      ?= g++
BUILD    := build
FUZZ_SECONDS ?= 20
WARN     := -Wall -Wextra -Wpedantic -Werror -Wshadow -Wconversion -Wno-sign-conversion
CFLAGS   ?= -O2 -g
LIB_CFLAGS := -std=c99 $(WARN) $(CFLAGS) -Isrc
LIB      := src/rosfuse.c src/rosfuse.h

.PHONY: test host fuzz clean check-nomalloc check-arduino mcu mcu-unit mcu-avr qemu-test

test: $(BUILD)/test_rosfuse $(BUILD)/test_rosfuse_san check-nomalloc check-arduino
	$(BUILD)/test_rosfuse_san > $(BUILD)/san.log || (cat $(BUILD)/san.log; exit 1)
	$(BUILD)/test_rosfuse

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/rosfuse.o: $(LIB) | $(BUILD)
	$(CC) $(LIB_CFLAGS) -c src/rosfuse.c -o $@

$(BUILD)/test_rosfuse: tests/test_rosfuse.c $(BUILD)/rosfuse.o
	$(CC) $(LIB_CFLAGS) -Wno-conversion -Wno-float-conversion tests/test_rosfuse.c $(BUILD)/rosfuse.o -lm -o $@

$(BUILD)/test_rosfuse_san: tests/test_rosfuse.c $(LIB) | $(BUILD)
	$(CC) -std=c99 $(WARN) -Wno-conversion -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
	  -Isrc tests/test_rosfuse.c src/rosfuse.c -lm -o $@

# The library must not allocate: its object may reference no allocator symbol.
check-nomalloc: $(BUILD)/rosfuse.o
	@if nm -u $(BUILD)/rosfuse.o | grep -Ew 'malloc|calloc|realloc|free|alloca|new|delete'; then \
	  echo "rosfuse.o references an allocator"; exit 1; fi
	@echo "rosfuse.o: no dynamic allocation"

# The Arduino wrapper compiles against a minimal Stream stand-in (tests/arduino/Arduino.h).
check-arduino: src/ROSFuse.h tests/arduino/Arduino.h tests/arduino_sketch.cpp $(BUILD)/rosfuse.o
	$(CXX) -std=c++11 -Wall -Wextra -Werror -Isrc -Itests/arduino tests/arduino_sketch.cpp \
	  $(BUILD)/rosfuse.o -o $(BUILD)/arduino_sketch
	$(BUILD)/arduino_sketch

host: $(BUILD)/rosfuse_host

# Built with string members as long as a packet allows, at any position, so the parse mode has no
# MCU-only limit.
$(BUILD)/rosfuse_host: tools/rosfuse_host.c $(LIB) | $(BUILD)
	$(CC) -std=c99 -D_POSIX_C_SOURCE=200809L -DROSFUSE_STRING_CAP=256 -DROSFUSE_STRING_SLOTS=32 $(WARN) -Wno-conversion \
	  $(CFLAGS) -Isrc tools/rosfuse_host.c src/rosfuse.c -o $@

$(BUILD)/fuzz_parser: fuzz/fuzz_parser.c $(LIB) | $(BUILD)
	@command -v $(CLANG) >/dev/null || { echo "make fuzz needs clang (apt-get install clang libclang-rt-14-dev)"; exit 1; }
	$(CLANG) -std=c99 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -Isrc \
	  fuzz/fuzz_parser.c src/rosfuse.c -o $@

fuzz: $(BUILD)/fuzz_parser
	mkdir -p $(BUILD)/corpus
	cp fuzz/seeds/* $(BUILD)/corpus/
	$(BUILD)/fuzz_parser -max_total_time=$(FUZZ_SECONDS) -max_len=4096 -rss_limit_mb=512 \
	  -timeout=5 -print_final_stats=1 -artifact_prefix=$(BUILD)/ $(BUILD)/corpus \
	  > $(BUILD)/fuzz.log 2>&1; rc=$$?; tail -n 25 $(BUILD)/fuzz.log; exit $$rc

# ---- Cortex-M4F (Teensy 3.6: NXP K66, thesis 4.1.13), run under QEMU's mps2-an386 ----------------
ARM_PREFIX ?= arm-none-eabi-
MCU_BUILD  := $(BUILD)/cortex-m4
MCU_ARCH   := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
MCU_OPT    ?= -O2
MCU_CFLAGS := -std=c99 -g $(MCU_OPT) -ffunction-sections -fdata-sections $(MCU_ARCH)
# RAM budgets: every library function's stack frame, and the demo's .data + .bss (the Teensy 3.6
# has 256 KB; the demo holds 1 context and 10 messages). The stack is reserved on top of that.
MCU_FRAME_BUDGET ?= 256
MCU_RAM_BUDGET   ?= 16384
MCU_STACK        ?= 4096
MCU_ELF    := $(MCU_BUILD)/rosfuse_demo.elf
MCU_BOARD  := mcu/cortex-m4
# qemu-test runs pytest from the repository root, so every path it uses is absolute
ROOT       := $(abspath $(CURDIR)/..)
PYTHON     ?= $(shell test -x $(ROOT)/.venv/bin/python && echo $(ROOT)/.venv/bin/python || echo python3)

$(MCU_BUILD):
	mkdir -p $(MCU_BUILD)

$(MCU_BUILD)/rosfuse.o: $(LIB) | $(MCU_BUILD)
	$(ARM_PREFIX)gcc $(MCU_CFLAGS) $(WARN) -fstack-usage -Wstack-usage=$(MCU_FRAME_BUDGET) -Isrc \
	  -c src/rosfuse.c -o $@

$(MCU_BUILD)/%.o: mcu/%.c mcu/board.h $(LIB) | $(MCU_BUILD)
	$(ARM_PREFIX)gcc $(MCU_CFLAGS) $(WARN) -Isrc -Imcu -c $< -o $@

$(MCU_BUILD)/board_%.o: $(MCU_BOARD)/%.c mcu/board.h $(LIB) | $(MCU_BUILD)
	$(ARM_PREFIX)gcc $(MCU_CFLAGS) -Wall -Wextra -Werror -Isrc -Imcu -c $< -o $@

# No start files and no syscall stubs: a C library function that needs an OS (or sbrk) fails to link.
$(MCU_ELF): $(MCU_BUILD)/rosfuse.o $(MCU_BUILD)/demo.o $(MCU_BUILD)/board_board.o \
            $(MCU_BUILD)/board_startup.o $(MCU_BOARD)/mps2_an386.ld
	$(ARM_PREFIX)gcc $(MCU_ARCH) -nostartfiles --specs=nano.specs -T $(MCU_BOARD)/mps2_an386.ld \
	  -Wl,--defsym=STACK_SIZE=$(MCU_STACK) -Wl,--gc-sections -Wl,-Map=$(MCU_BUILD)/rosfuse_demo.map \
	  $(filter %.o,$^) -o $@

# The unit tests on the target: build/cortex-m4/test_rosfuse.elf, run with QEMU semihosting
# (qemu-system-arm -M mps2-an386 -semihosting-config enable=on,target=native -kernel ...).
MCU_UNIT := $(MCU_BUILD)/test_rosfuse.elf
$(MCU_UNIT): tests/test_rosfuse.c $(MCU_BOARD)/unit_main.c $(MCU_BUILD)/rosfuse.o $(MCU_BUILD)/board_startup.o \
             $(MCU_BOARD)/mps2_an386.ld
	$(ARM_PREFIX)gcc $(MCU_CFLAGS) -Isrc -Dmain=test_main -c tests/test_rosfuse.c -o $(MCU_BUILD)/test_rosfuse.o
	$(ARM_PREFIX)gcc $(MCU_CFLAGS) -c $(MCU_BOARD)/unit_main.c -o $(MCU_BUILD)/unit_main.o
	$(ARM_PREFIX)gcc $(MCU_ARCH) --specs=rdimon.specs -nostartfiles -T $(MCU_BOARD)/mps2_an386.ld \
	  -Wl,--defsym=STACK_SIZE=65536 -Wl,--defsym=end=_ebss -Wl,--gc-sections $(MCU_BUILD)/test_rosfuse.o \
	  $(MCU_BUILD)/unit_main.o $(MCU_BUILD)/rosfuse.o $(MCU_BUILD)/board_startup.o -lm -o $@

mcu-unit: $(MCU_UNIT)

mcu: $(MCU_ELF)
	$(ARM_PREFIX)size $(MCU_BUILD)/rosfuse.o $(MCU_ELF)
	sh mcu/footprint.sh cortex-m4 $(ARM_PREFIX)size $(ARM_PREFIX)nm $(MCU_BUILD)/rosfuse.o $(MCU_ELF) \
	  $(MCU_RAM_BUDGET) $(MCU_STACK) $(MCU_BUILD)/rosfuse.su $(MCU_BUILD)/rosfuse_demo.map

# ---- ATmega2560 (Arduino Mega, 8 KB RAM: the tightest case), run under simavr --------------------
AVR_BUILD  := $(BUILD)/atmega2560
AVR_ARCH   := -mmcu=atmega2560 -DF_CPU=16000000UL
# the demo carries no strings: one 16-byte string slot per message instead of 8 x 64
AVR_LIMITS := -DROSFUSE_STRING_SLOTS=1 -DROSFUSE_STRING_CAP=16
AVR_CFLAGS := -std=c99 -g -Os -ffunction-sections -fdata-sections $(AVR_ARCH) $(AVR_LIMITS)
AVR_RAM_BUDGET ?= 6144
AVR_STACK      ?= 2048
AVR_ELF    := $(AVR_BUILD)/rosfuse_demo.elf

$(AVR_BUILD):
	mkdir -p $(AVR_BUILD)

$(AVR_BUILD)/rosfuse.o: $(LIB) | $(AVR_BUILD)
	avr-gcc $(AVR_CFLAGS) $(WARN) -fstack-usage -Wstack-usage=$(MCU_FRAME_BUDGET) -Isrc -c src/rosfuse.c -o $@

$(AVR_BUILD)/demo.o: mcu/demo.c mcu/board.h $(LIB) | $(AVR_BUILD)
	avr-gcc $(AVR_CFLAGS) $(WARN) -Isrc -Imcu -c $< -o $@

$(AVR_BUILD)/board.o: mcu/avr/board.c mcu/board.h $(LIB) | $(AVR_BUILD)
	avr-gcc $(AVR_CFLAGS) -Wall -Wextra -Werror -Isrc -Imcu -c $< -o $@

$(AVR_ELF): $(AVR_BUILD)/rosfuse.o $(AVR_BUILD)/demo.o $(AVR_BUILD)/board.o
	avr-gcc $(AVR_ARCH) -Wl,--gc-sections -Wl,-Map=$(AVR_BUILD)/rosfuse_demo.map $^ -o $@

# simavr with USART0 on a pty (libsimavr-dev); the tests boot the AVR demo with it
$(BUILD)/simavr_pty: tools/simavr_pty.c | $(BUILD)
	$(CC) -std=gnu99 -O2 -Wall -Wextra -Werror -I/usr/include/simavr tools/simavr_pty.c -lsimavr -o $@

mcu-avr: $(AVR_ELF) $(BUILD)/simavr_pty
	avr-size $(AVR_BUILD)/rosfuse.o $(AVR_ELF)
	sh mcu/footprint.sh atmega2560 avr-size avr-nm $(AVR_BUILD)/rosfuse.o $(AVR_ELF) \
	  $(AVR_RAM_BUDGET) $(AVR_STACK) $(AVR_BUILD)/rosfuse.su $(AVR_BUILD)/rosfuse_demo.map

# QEMU_TEST_ARGS: more pytest arguments, e.g. QEMU_TEST_ARGS='-k cortex' (this tree's src/ first on
# the path, so a worktree tests its own code)
qemu-test: mcu mcu-unit
	cd $(ROOT) && PYTHONPATH=$(ROOT)/src$${PYTHONPATH:+:$$PYTHONPATH} $(PYTHON) -m pytest -q \
	  tests/rosfuse/test_rosfuse_qemu.py $(QEMU_TEST_ARGS)

clean:
	rm -rf $(BUILD)
