# Local firmware build, tests and virtual rig, with Debian's avr-gcc and Arduino core (no PlatformIO,
# no network). platformio.ini builds the same sources for users with PlatformIO.
#
#   make firmware       build/firmware/blurmeter.elf + .hex, prints flash/RAM use, fails below the
#                       free-memory gate (6 % of flash, 25 % of static RAM)
#   make firmware-pio   build/firmware-pio/blurmeter.elf + .hex: what PlatformIO's `uno` env builds
#                       (platformio.ini's [avr] build_flags), same gate
#   make test-firmware  GoogleTest host tests of bm_core, the PlatformIO native-env check, then the
#                       simavr end-to-end tests of both builds and both size gates
#   make check-pio-native  compiles and runs what `pio test -e native` would build (offline;
#                       with pio on the PATH or PIO=/path/to/pio also `pio project config`)
#   make virtual-rig    the real firmware in simavr, real time, serial port on a pty (Ctrl-C stops;
#                       LINK=/tmp/blurmeter-rig adds a fixed symlink to the pty); like a board it
#                       resets on every open of the port (VRIG_ARGS=--no-reset-on-open: not)
#   make sim            just the simavr harness (build/sim/bmsim)
#   make flash          write the hex to a board with avrdude (PORT=/dev/ttyACM0, BAUD=115200)
#   make clean
#
# Flash budget: 32256 bytes = 32 KiB minus the 512-byte Optiboot bootloader of the Uno (and of a Nano
# with the "new bootloader"); a Nano with the old 2 KiB bootloader has 30720. RAM: 2048 bytes.

# No built-in rules: the dependency files name the Arduino core's headers, and with `make -B`
# make's implicit "new: new.cpp" rule compiled the core's new.cpp over its header `new` (in
# /usr/share/arduino, as root on a CI machine). Every rule this build needs is written below.
MAKEFLAGS += --no-builtin-rules
.SUFFIXES:

AVR_CORE   ?= /usr/share/arduino/hardware/arduino/avr
MCU        ?= atmega328p
F_CPU      ?= 16000000L
FLASH_MAX  ?= 32256
RAM_MAX    ?= 2048
# Minimum free share (percent) of flash and of static RAM; a build fails below it.
MIN_FREE_FLASH_PCT ?= 6
MIN_FREE_RAM_PCT ?= 25

CC_AVR   := avr-gcc
CXX_AVR  := avr-g++
AR_AVR   := avr-gcc-ar
OBJCOPY  := avr-objcopy
SIZE     := avr-size

BUILD    := build
FW_OUT   := $(BUILD)/firmware
SIM_OUT  := $(BUILD)/sim
HOST_OUT := $(BUILD)/firmware-host

# V=1 shows the full compiler command lines.
ifeq ($(V),1)
Q :=
else
Q := @
endif

PYTHON ?= $(firstword $(wildcard $(CURDIR)/.venv/bin/python) python3)

CORE_DIR    := $(AVR_CORE)/cores/arduino
VARIANT_DIR := $(AVR_CORE)/variants/standard

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)

APP_SRC  := $(wildcard firmware/src/*.cpp) $(wildcard firmware/lib/bm_core/*.cpp)

# The Arduino IDE's flags (platform.txt / boards.txt, "uno"); ARDUINO=10813 = IDE 1.8.13.
DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10813 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
INCLUDES := -I$(CORE_DIR) -I$(VARIANT_DIR) -Ifirmware/include -Ifirmware/lib/bm_core -Ifirmware/src
# Size (the PlatformIO configuration must keep 6 % of flash free): -mcall-prologues shares the
# register save/restore code, LTO may not fold every function used once into its caller, and
# -fshort-enums makes the state enums one byte (everything, the Arduino core included, is built
# with it, so no two objects disagree on a layout); bm_core (no timing-critical code, and
# library.json says the same for PlatformIO) is also built without inlining of small functions.
# Together ~2.2 KB. Also -mstrict-X (the X register only for what it can address) and no GCSE,
# value-range propagation or partial redundancy elimination: with gcc-avr 5.4 at -Os these passes
# grow this firmware (measured: 284 bytes without them; none is needed for correctness). No
# interprocedural constant propagation either: its per-call-site clones (".constprop") of the
# rig's and the controller's functions duplicated code (-170 bytes without it).
# platformio.ini passes the same flags.
SIZE_FLAGS := -mcall-prologues -fno-inline-functions-called-once -fno-move-loop-invariants \
              -fshort-enums -mstrict-X -fno-gcse -fno-tree-vrp -fno-tree-pre -fno-ipa-cp
CORE_FLAGS := -fno-inline-small-functions
COMMON   := -g -Os $(SIZE_FLAGS) -Wall -ffunction-sections -fdata-sections -flto -MMD -MP $(DEFS) $(INCLUDES)
CFLAGS_AVR   := $(COMMON) -std=gnu11 -fno-fat-lto-objects
# gcc-avr 5.4 lacks DECIMAL_DIG in <float.h> as WString.cpp expects it.
CXXFLAGS_AVR := $(COMMON) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics \
                -Wno-error=narrowing -DDECIMAL_DIG=__DECIMAL_DIG__
ASFLAGS_AVR  := -g -x assembler-with-cpp -flto -MMD -MP $(DEFS) $(INCLUDES)
LDFLAGS_AVR  := -Os $(SIZE_FLAGS) -g -flto -fuse-linker-plugin -Wl,--gc-sections -mmcu=$(MCU) -mrelax

# No Wire: the LCD runs on firmware/src/i2c_master.cpp (in the PlatformIO builds too).
CORE_OBJ := $(patsubst $(AVR_CORE)/%,$(FW_OUT)/arduino/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))
APP_OBJ  := $(patsubst %,$(FW_OUT)/app/%.o,$(APP_SRC))

ELF := $(FW_OUT)/blurmeter.elf
HEX := $(FW_OUT)/blurmeter.hex
CORE_LIB := $(FW_OUT)/libarduino.a

# The PlatformIO `uno` configuration: the application compiled with platformio.ini's [avr]
# build_flags as written there (read from the file, so a flag added there is built and tested
# here too). The Arduino core library is shared with the build above (same flags).
PIO_OUT   := $(BUILD)/firmware-pio
# (A wheel's copy of the sources has no platformio.ini and builds only `make firmware`.)
PIO_FLAGS := $(if $(wildcard platformio.ini),$(shell sed -n '/^\[avr\]/,/^\[/{/^build_flags *=/,/^[^ ]/{/^    /p}}' platformio.ini))
PIO_APP_OBJ := $(patsubst %,$(PIO_OUT)/app/%.o,$(APP_SRC))
PIO_ELF := $(PIO_OUT)/blurmeter.elf
PIO_HEX := $(PIO_OUT)/blurmeter.hex

SIM_SRC  := $(wildcard firmware/sim/*.c)
SIM_HDR  := $(wildcard firmware/sim/*.h)
BMSIM    := $(SIM_OUT)/bmsim
SIM_CFLAGS := -O2 -g -Wall -Wextra -Wno-unused-parameter -I/usr/include/simavr \
              -I/usr/include/simavr/parts -Ifirmware/include
SIM_LIBS := -lsimavr -lsimavrparts -lelf -lm -lpthread -lutil

PORT ?= /dev/ttyACM0
# Optiboot on an Uno and a "new bootloader" Nano listens at 115200; an old-bootloader Nano at 57600.
BAUD ?= 115200

.PHONY: all firmware firmware-pio size size-pio sim test-firmware test-host check-pio-native \
        test-e2e virtual-rig flash clean

all: firmware

firmware: $(HEX) size

firmware-pio: $(PIO_HEX) size-pio

# $(call size_gate,LABEL,ELF): prints flash and static RAM use and fails below the gate.
define size_gate
	@$(SIZE) -A $(2) | awk -v name=$(1) -v fmax=$(FLASH_MAX) -v rmax=$(RAM_MAX) \
	  -v fpct=$(MIN_FREE_FLASH_PCT) -v rpct=$(MIN_FREE_RAM_PCT) ' \
	  $$1 == ".text" { text = $$2 } $$1 == ".data" { data = $$2 } \
	  $$1 == ".bss" { bss = $$2 } $$1 == ".noinit" { noinit = $$2 } \
	  END { flash = text + data; ram = data + bss + noinit; \
	    printf "%s: flash %d / %d bytes (%.1f%% free, Optiboot), static RAM %d / %d bytes (%.1f%% free; the rest is stack)\n", \
	      name, flash, fmax, 100 * (fmax - flash) / fmax, ram, rmax, 100 * (rmax - ram) / rmax; \
	    if ((fmax - flash) * 100 < fpct * fmax || (rmax - ram) * 100 < rpct * rmax) { \
	      printf "%s: FAIL: less than %d%% of flash or %d%% of static RAM would be free\n", name, fpct, rpct; \
	      exit 1 } }'
endef

size: $(ELF)
	$(call size_gate,firmware,$(ELF))

size-pio: $(PIO_ELF)
	$(call size_gate,firmware-pio,$(PIO_ELF))

$(HEX): $(ELF)
	$(Q)$(OBJCOPY) -O ihex -R .eeprom $< $@

$(ELF): $(APP_OBJ) $(CORE_LIB)
	@echo "  LD      $@"
	$(Q)$(CC_AVR) $(LDFLAGS_AVR) -o $@ $(APP_OBJ) $(CORE_LIB) -lm

# Every object depends on this Makefile too: a changed flag rebuilds everything.
# The core goes into a static library through avr-gcc-ar (LTO plugin): plain avr-ar drops the LTO
# symbol table and the link then fails with "undefined reference to main".
$(CORE_LIB): $(CORE_OBJ)
	@rm -f $@
	@echo "  AR      $@"
	$(Q)$(AR_AVR) rcs $@ $^

$(FW_OUT)/arduino/%.c.o: $(AVR_CORE)/%.c Makefile
	@mkdir -p $(@D)
	@echo "  CC      $<"
	$(Q)$(CC_AVR) -c $(CFLAGS_AVR) -w $< -o $@

$(FW_OUT)/arduino/%.cpp.o: $(AVR_CORE)/%.cpp Makefile
	@mkdir -p $(@D)
	@echo "  CXX     $<"
	$(Q)$(CXX_AVR) -c $(CXXFLAGS_AVR) -w $< -o $@

$(FW_OUT)/arduino/%.S.o: $(AVR_CORE)/%.S Makefile
	@mkdir -p $(@D)
	@echo "  AS      $<"
	$(Q)$(CC_AVR) -c $(ASFLAGS_AVR) $< -o $@

$(FW_OUT)/app/%.cpp.o: %.cpp Makefile
	@mkdir -p $(@D)
	@echo "  CXX     $<"
	$(Q)$(CXX_AVR) -c $(CXXFLAGS_AVR) $(if $(findstring bm_core,$<),$(CORE_FLAGS)) -Wextra $< -o $@

$(PIO_HEX): $(PIO_ELF)
	$(Q)$(OBJCOPY) -O ihex -R .eeprom $< $@

$(PIO_ELF): $(PIO_APP_OBJ) $(CORE_LIB) platformio.ini
	@echo "  LD      $@"
	$(Q)$(CC_AVR) $(LDFLAGS_AVR) $(PIO_FLAGS) -o $@ $(PIO_APP_OBJ) $(CORE_LIB) -lm

$(PIO_OUT)/app/%.cpp.o: %.cpp platformio.ini Makefile
	@mkdir -p $(@D)
	@echo "  CXX     $<"
	$(Q)$(CXX_AVR) -c $(CXXFLAGS_AVR) $(PIO_FLAGS) $(if $(findstring bm_core,$<),$(CORE_FLAGS)) -Wextra $< -o $@

-include $(CORE_OBJ:.o=.d) $(APP_OBJ:.o=.d) $(PIO_APP_OBJ:.o=.d)

sim: $(BMSIM)

$(BMSIM): $(SIM_SRC) $(SIM_HDR) firmware/include/pins.h
	@mkdir -p $(@D)
	@echo "  HOSTCC  $@"
	$(Q)gcc $(SIM_CFLAGS) -o $@ $(SIM_SRC) $(SIM_LIBS)

# The size gates run last so a too-large build still gets its tests run (and then fails).
test-firmware: test-host check-pio-native test-e2e size size-pio

test-host:
	cmake -S firmware/test/host -B $(HOST_OUT) > /dev/null
	cmake --build $(HOST_OUT) -j2
	ctest --test-dir $(HOST_OUT) --output-on-failure

# PlatformIO cannot build offline; this compiles the native env's test application from
# platformio.ini's own settings with g++ and GoogleTest (no gtest_main) and runs it. A pio on the
# PATH (or PIO=...) also gets `pio project config` run on the file, which works offline.
PIO ?= $(shell command -v pio 2>/dev/null)
check-pio-native:
	$(PYTHON) firmware/test/check_pio_native.py $(if $(PIO),--pio $(PIO))

# simavr's exit code is always 0; the tests judge the firmware by what it printed and did.
test-e2e: $(HEX) $(PIO_HEX) sim
	BM_REQUIRE_SIM=1 $(PYTHON) -m pytest firmware/sim -q -p no:cacheprovider

# LINK=/tmp/blurmeter-rig also makes a stable symlink to the pty; VRIG_ARGS passes harness
# options (e.g. VRIG_ARGS="--set lcd=0 --set jitter_us=20"; see docs/firmware.md).
virtual-rig: $(HEX) sim
	$(BMSIM) --elf $(ELF) --pty --realtime $(if $(LINK),--link $(LINK)) $(VRIG_ARGS)

flash: firmware
	avrdude -p m328p -c arduino -P $(PORT) -b $(BAUD) -D -U flash:w:$(HEX):i

clean:
	rm -rf $(FW_OUT) $(PIO_OUT) $(SIM_OUT) $(HOST_OUT) $(BUILD)/pio-native
