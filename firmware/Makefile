# smatui firmware: plain avr-gcc build of the sketch against Debian's Arduino core (arduino-core-avr),
# host tests of the C core, and the simavr harness that runs the firmware as an emulated rig.
#
#   make              firmware ELF + HEX, prints flash/RAM use, fails above the budget (64 KB flash, 4 KB RAM)
#   make test         host unit tests of core/ (gcc, ASan/UBSan) against ../firmware/test_vectors.json
#   make harness      the simavr harness (needs libsimavr-dev, libelf-dev)
#   make emulator     firmware + harness (what `--rig emulated` builds)
#   make flash PORT=/dev/ttyACM0   upload with avrdude

BUILD ?= build
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/mega
WIRE_DIR := $(ARDUINO_DIR)/libraries/Wire/src

FLASH_BUDGET := 65536
RAM_BUDGET := 4096

AVR_CC := avr-gcc
AVR_CXX := avr-g++
MCU := atmega2560
F_CPU := 16000000L
# DECIMAL_DIG: Arduino core 1.8.7 with gcc-avr 5.4 fails in WString.cpp without it.
# SERIAL_TX_BUFFER_SIZE: one telemetry frame plus a few ACKs fit without blocking (must match across all objects).
AVR_DEFS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR \
	-DDECIMAL_DIG=__DECIMAL_DIG__ -DSERIAL_TX_BUFFER_SIZE=128
AVR_INC := -I$(CORE_DIR) -I$(VARIANT_DIR) -I$(WIRE_DIR) -I$(WIRE_DIR)/utility -Icore
AVR_OPT := -Os -g -ffunction-sections -fdata-sections
AVR_CFLAGS := $(AVR_DEFS) $(AVR_INC) $(AVR_OPT) -std=gnu11 -w
AVR_CXXFLAGS := $(AVR_DEFS) $(AVR_INC) $(AVR_OPT) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics -w
FW_CFLAGS := $(AVR_DEFS) -Icore $(AVR_OPT) -std=gnu99 -Wall -Wextra -Werror
SKETCH_CXXFLAGS := $(AVR_DEFS) $(AVR_INC) $(AVR_OPT) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -Wall -Werror

FW := $(BUILD)/smatui_fw
CORE_C := $(wildcard $(CORE_DIR)/*.c) $(WIRE_DIR)/utility/twi.c
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp) $(WIRE_DIR)/Wire.cpp
CORE_S := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst %,$(BUILD)/arduino/%.o,$(notdir $(CORE_C) $(CORE_CXX) $(CORE_S)))
SMA_SRC := core/sma_proto.c core/sma_core.c core/sma_sensors.c
SMA_HDR := core/sma_proto.h core/sma_core.h core/sma_sensors.h
SMA_OBJ := $(BUILD)/sma_proto.o $(BUILD)/sma_core.o $(BUILD)/sma_sensors.o

vpath %.c $(CORE_DIR) $(WIRE_DIR)/utility
vpath %.cpp $(CORE_DIR) $(WIRE_DIR)
vpath %.S $(CORE_DIR)

.PHONY: all firmware size test harness emulator flash clean

all: firmware

firmware: $(FW).hex size

$(BUILD)/arduino/%.c.o: %.c | $(BUILD)/arduino
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/arduino/%.cpp.o: %.cpp | $(BUILD)/arduino
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/arduino/%.S.o: %.S | $(BUILD)/arduino
	$(AVR_CC) $(AVR_DEFS) $(AVR_INC) -x assembler-with-cpp -c $< -o $@

# Linking through an archive keeps Serial1-3 and other unused parts of the core out of the image.
$(BUILD)/libarduino.a: $(CORE_OBJ)
	rm -f $@
	avr-ar rcs $@ $^

$(BUILD)/sma_%.o: core/sma_%.c $(SMA_HDR) | $(BUILD)
	$(AVR_CC) $(FW_CFLAGS) -c $< -o $@

$(BUILD)/smatui_fw.o: smatui_fw/smatui_fw.ino $(SMA_HDR) | $(BUILD)
	$(AVR_CXX) $(SKETCH_CXXFLAGS) -x c++ -c $< -o $@

$(FW).elf: $(BUILD)/smatui_fw.o $(SMA_OBJ) $(BUILD)/libarduino.a
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $@ $(BUILD)/smatui_fw.o $(SMA_OBJ) $(BUILD)/libarduino.a -lm

$(FW).hex: $(FW).elf
	avr-objcopy -O ihex -R .eeprom $< $@

# Flash = .text + .data (initialised data is stored in flash); static RAM = .data + .bss + .noinit.
size: $(FW).elf
	@avr-size -A $< | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) \
	  '$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	  END{f=t+d; r=d+b+n; \
	      printf "firmware size: flash %d bytes (%.1f%% of %d budget), RAM %d bytes static (%.1f%% of %d budget)\n", f, 100*f/fb, fb, r, 100*r/rb, rb; \
	      if (f>fb || r>rb) {print "firmware exceeds its budget" > "/dev/stderr"; exit 1}}'

# ---- host tests of the C core ----------------------------------------------------------------------------------
HOST_CC ?= gcc
HOST_CFLAGS := -std=c99 -Wall -Wextra -Werror -g -O1 -fsanitize=address,undefined -fno-sanitize-recover=all

$(BUILD)/host/test_core: tests/test_core.c $(SMA_SRC) $(SMA_HDR) | $(BUILD)/host
	$(HOST_CC) $(HOST_CFLAGS) tests/test_core.c $(SMA_SRC) -lm -o $@

test: $(BUILD)/host/test_core
	$(BUILD)/host/test_core test_vectors.json

# ---- simavr harness ------------------------------------------------------------------------------------------
HARNESS_CFLAGS := -std=gnu99 -O2 -g -Wall -Wextra -Werror -Wno-unused-parameter -I/usr/include/simavr -Icore
$(BUILD)/smatui_harness: harness/harness.c core/sma_proto.c core/sma_proto.h | $(BUILD)
	$(HOST_CC) $(HARNESS_CFLAGS) harness/harness.c core/sma_proto.c -o $@ -lsimavr -lelf -lutil -lm

harness: $(BUILD)/smatui_harness

emulator: $(FW).hex size $(BUILD)/smatui_harness

# ---- upload to a real board ----------------------------------------------------------------------------------
PORT ?= /dev/ttyACM0
flash: $(FW).hex size
	avrdude -c wiring -p m2560 -b 115200 -P $(PORT) -D -U flash:w:$(FW).hex:i

$(BUILD) $(BUILD)/arduino $(BUILD)/host:
	mkdir -p $@

clean:
	rm -rf $(BUILD)
