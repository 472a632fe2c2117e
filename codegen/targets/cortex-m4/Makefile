# Cortex-M4F (QEMU mps2-an386) build.  Reusable from a generated project:
#   make -f <this dir>/Makefile TARGET=step APP_SRCS="main.c gen.c" \
#        EXTRA_INCS="-Igen" EXTRA_CFLAGS="-DFOO" BUILD=build
# Variables:
#   TARGET        output name (elf = $(BUILD)/$(TARGET).elf)          [selftest]
#   APP_SRCS      application sources (must define main)               [selftest.c]
#   EXTRA_SRCS    additional sources (e.g. generated solver code)
#   EXTRA_INCS    additional -I flags
#   EXTRA_CFLAGS  additional compiler flags
#   EXTRA_LDFLAGS additional linker flags (e.g. -Wl,--defsym=RT_STACK_SIZE=0x8000)
#   OPT           optimisation level                                   [-O2]
#   ICOUNT_SHIFT  qemu -icount shift (sets RT_ICOUNT_SHIFT too)           [6]
#   BUILD         object/output directory                              [build]

TGT_DIR := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))

CROSS   ?= arm-none-eabi-
CC      := $(CROSS)gcc
SIZE    := $(CROSS)size
QEMU    ?= qemu-system-arm
TIMEOUT ?= 60

TARGET       ?= selftest
APP_SRCS     ?= $(TGT_DIR)/selftest.c
EXTRA_SRCS   ?=
EXTRA_INCS   ?=
EXTRA_CFLAGS ?=
EXTRA_LDFLAGS?=
OPT          ?= -O2
ICOUNT_SHIFT ?= 6
BUILD        ?= build

ARCH    := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CFLAGS  := $(ARCH) $(OPT) -g -std=c99 -Wall -Wextra -ffunction-sections -fdata-sections \
           -DRT_ICOUNT_SHIFT=$(ICOUNT_SHIFT) -I$(TGT_DIR) $(EXTRA_INCS) $(EXTRA_CFLAGS)
LDFLAGS := $(ARCH) --specs=rdimon.specs -nostartfiles -T $(TGT_DIR)/mps2_an386.ld \
           -Wl,--gc-sections -Wl,-Map=$(BUILD)/$(TARGET).map $(EXTRA_LDFLAGS)
LDLIBS  := -lm

RT_SRCS := $(TGT_DIR)/startup.c $(TGT_DIR)/semihost.c $(TGT_DIR)/rt_target.c
SRCS    := $(RT_SRCS) $(APP_SRCS) $(EXTRA_SRCS)
OBJS    := $(addprefix $(BUILD)/obj/,$(addsuffix .o,$(subst /,_,$(basename $(abspath $(SRCS))))))

ELF := $(BUILD)/$(TARGET).elf

# Stamp files so that changing flags / source lists triggers a rebuild.
CFLAGS_STAMP := $(BUILD)/obj/cflags.stamp
LINK_STAMP   := $(BUILD)/$(TARGET).link.stamp
define update_stamp
$(shell mkdir -p $(dir $(1)); echo '$(2)' | cmp -s - $(1) || echo '$(2)' > $(1))
endef
ifeq ($(filter clean,$(MAKECMDGOALS)),)
$(call update_stamp,$(CFLAGS_STAMP),$(CC) $(CFLAGS))
$(call update_stamp,$(LINK_STAMP),$(OBJS) $(LDFLAGS) $(LDLIBS))
endif

QEMU_FLAGS := -M mps2-an386 -nographic -monitor none -serial none -semihosting \
              -icount shift=$(ICOUNT_SHIFT),align=off,sleep=off

.PHONY: all run size clean
all: $(ELF) size

# one object per source; the object name encodes the full path (no collisions)
define obj_rule
$(BUILD)/obj/$(subst /,_,$(basename $(abspath $(1)))).o: $(1) $$(CFLAGS_STAMP) | $(BUILD)/obj
	$$(CC) $$(CFLAGS) -MMD -MP -c $$< -o $$@
endef
$(foreach s,$(SRCS),$(eval $(call obj_rule,$(s))))

$(BUILD)/obj:
	mkdir -p $@

$(ELF): $(OBJS) $(LINK_STAMP)
	$(CC) $(LDFLAGS) $(OBJS) $(LDLIBS) -o $@

-include $(OBJS:.o=.d)

size: $(ELF)
	$(SIZE) $(ELF)

run: $(ELF)
	timeout $(TIMEOUT) $(QEMU) $(QEMU_FLAGS) -kernel $(ELF)

# NOTE: `make run` (re)builds $(ELF) from the *current* variables; pass the same
# APP_SRCS/EXTRA_* as for the build, or just use ./qemu-run.sh $(ELF).

clean:
	rm -rf $(BUILD)
