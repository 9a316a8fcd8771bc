# Rig firmware builds (docs/firmware.md).
#   make host ARM=spring-gear       the host build (its pins served by orchestrator/hil/firmware_plant.py)
#   make unit-tests ARM=...         the C unit tests of the core (run by tests/test_firmware.py)
#   make cortex-m3 ARM=...          the core alone for the Due's SAM3X8E, with its sizes
#   make mega ARM=...               the Arduino sketch for the Mega 2560 (arduino-builder)
# ARM is spring-gear or antagonistic; BUILD is where everything goes.
ARM ?= spring-gear
PYTHON ?= ../.venv/bin/python
BUILD ?= ../build/firmware
OUT := $(BUILD)/$(ARM)
WIRING := core/wiring_$(subst -,_,$(ARM)).c
CORE := core/framing.c core/rig.c $(WIRING)
HEADERS := core/pamrig.h core/wiring.h $(OUT)/pamrig_schema.h
CC ?= cc
WARNINGS := -std=c99 -Wall -Wextra -Werror -pedantic
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_FLAGS := -mcpu=cortex-m3 -mthumb -Os -ffunction-sections -fdata-sections $(WARNINGS)

.PHONY: host unit-tests cortex-m3 mega schema
.DELETE_ON_ERROR:

schema: $(OUT)/pamrig_schema.h

# generated from the Python schema (the rig emulator's plant adapters and the plant cores)
$(OUT)/pamrig_schema.h: tools/gen_schema.py $(wildcard ../orchestrator/hil/*.py ../fmus/pam_plant/*.py)
	$(PYTHON) tools/gen_schema.py $(ARM) $@

host: $(OUT)/pamrig-host
$(OUT)/pamrig-host: $(CORE) host/host_main.c host/pins.h $(HEADERS)
	$(CC) -O2 $(WARNINGS) -D_GNU_SOURCE -Icore -Ihost -I$(OUT) -o $@ $(CORE) host/host_main.c

unit-tests: $(OUT)/test_core
$(OUT)/test_core: $(CORE) tests/test_core.c $(HEADERS)
	$(CC) -O1 -g $(WARNINGS) -Icore -I$(OUT) -o $@ $(CORE) tests/test_core.c -lm

# the core, its wiring and one rig instance, linked for the SAM3X8E (no board HAL:
# the Due's Arduino core is not packaged in Debian)
cortex-m3: $(OUT)/cortex-m3/pamrig.elf
	$(ARM_SIZE) -A $< | awk '/^\.text|^\.data|^\.bss|^\.rodata/ {print}'
	$(ARM_SIZE) $<
$(OUT)/cortex-m3/pamrig.elf: $(CORE) tools/size_probe.c $(HEADERS)
	mkdir -p $(@D)
	$(ARM_CC) $(ARM_FLAGS) -Icore -I$(OUT) --specs=nano.specs --specs=nosys.specs -nostartfiles \
	    -Wl,--gc-sections -Wl,-e,size_probe_main -o $@ $(CORE) tools/size_probe.c

mega: schema
	$(PYTHON) tools/build_arduino.py --arm $(ARM) --header $(OUT)/pamrig_schema.h --build $(OUT)/mega
