# Build of an rtmhempc FMU's binary from its sources (the FMU's sources/fmu/):
#   make -C sources/fmu FMI_INCLUDE=<directory of fmi2Functions.h>   -> build/$(MODEL_ID).so
# The controller's tree (sources/) is built by its own Makefile into sources/build-fmu/, then
# linked whole with the FMI wrapper rtm_fmi2.c. config.mk (generated) names PREFIX and MODEL_ID.
include config.mk

FMI_INCLUDE ?= $(error FMI_INCLUDE must name the directory of the FMI 2.0 headers (fmi2Functions.h))
OPT     ?= -O2
BUILD   ?= build
TREE    := $(abspath ..)
LIB     := $(TREE)/build-fmu/lib$(PREFIX)ctrl.a
STRICT  := -std=c99 -Wall -Wextra -Werror

$(BUILD)/$(MODEL_ID).so: $(BUILD)/rtm_fmi2.o $(LIB)
	$(CC) -shared -o $@ $< -Wl,--whole-archive $(LIB) -Wl,--no-whole-archive -lm

$(BUILD)/rtm_fmi2.o: rtm_fmi2.c rtm_fmu_config.h
	@mkdir -p $(BUILD)
	$(CC) $(STRICT) $(OPT) -fPIC -I. -I$(TREE) -I$(FMI_INCLUDE) -c $< -o $@

$(LIB): FORCE
	$(MAKE) -C $(TREE) TARGET=host OPT="$(OPT)" BUILD=$(TREE)/build-fmu $@

clean:
	rm -rf $(BUILD) $(TREE)/build-fmu
FORCE:
.PHONY: clean FORCE
