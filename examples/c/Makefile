# C examples on the generated controller (generated/paper_outI, committed).
#
#   make                       build controller_demo and bench_law in build/
#   make run                   closed loop of the centering task (centering.txt)
#   make bench                 time the control law in a tight C loop
#   make BUILD=/tmp/x CC=clang CFLAGS="-O3"     out-of-tree, another compiler/flags
#
# centering.txt is written by `python3 make_input.py` (the centering task's initial
# state, the default parameters and its reference).

HERE := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
GEN ?= $(abspath $(HERE)../../generated/paper_outI)
BUILD ?= $(HERE)build
CFLAGS ?= -O2 -fno-semantic-interposition -march=native -ffp-contract=off
LDLIBS = -lm
INPUT ?= $(HERE)centering.txt

all: $(BUILD)/controller_demo $(BUILD)/bench_law

$(BUILD):
	mkdir -p $@

$(BUILD)/paper_outI_control.o: $(GEN)/paper_outI_control.c | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/controller_demo: $(HERE)main.c $(HERE)example_io.h $(BUILD)/paper_outI_control.o
	$(CC) $(CFLAGS) -I$(GEN) $(filter %.c %.o,$^) -o $@ $(LDLIBS)

$(BUILD)/bench_law: $(HERE)bench_law.c $(HERE)example_io.h $(BUILD)/paper_outI_control.o
	$(CC) $(CFLAGS) -I$(GEN) $(filter %.c %.o,$^) -o $@ $(LDLIBS)

run: $(BUILD)/controller_demo
	$(BUILD)/controller_demo $(INPUT)

bench: $(BUILD)/bench_law
	$(BUILD)/bench_law $(INPUT)

clean:
	rm -f $(BUILD)/controller_demo $(BUILD)/bench_law $(BUILD)/paper_outI_control.o

.PHONY: all run bench clean
