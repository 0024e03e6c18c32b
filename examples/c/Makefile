# C examples on the generated controller (generated/paper_outI, committed), with make
# alone (no CMake; CMakeLists.txt beside this file builds the same with CMake).
#
#   make                       build controller_demo, rt_loop and bench_law in build/
#   make run                   closed loop of the centering task (centering.txt)
#   make rt                    the fixed-rate real-time loop (3 s at 1 kHz)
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
MODEL = paper_outI
GROUPS = control dynamics forces rt
OBJS = $(GROUPS:%=$(BUILD)/$(MODEL)_%.o)
HEADERS = $(wildcard $(GEN)/*.h) $(HERE)example_io.h
PROGRAMS = $(BUILD)/controller_demo $(BUILD)/rt_loop $(BUILD)/bench_law

all: $(PROGRAMS)

$(BUILD):
	mkdir -p $@

$(BUILD)/$(MODEL)_%.o: $(GEN)/$(MODEL)_%.c $(wildcard $(GEN)/*.h) | $(BUILD)
	$(CC) $(CFLAGS) -fPIC -I$(GEN) -c $< -o $@

$(BUILD)/lib$(MODEL).a: $(OBJS)
	$(AR) rcs $@ $^

$(BUILD)/controller_demo: $(HERE)main.c $(HEADERS) $(BUILD)/lib$(MODEL).a
	$(CC) $(CFLAGS) -I$(GEN) $(HERE)main.c $(BUILD)/lib$(MODEL).a -o $@ $(LDLIBS)

$(BUILD)/%: $(HERE)%.c $(HEADERS) $(BUILD)/lib$(MODEL).a
	$(CC) $(CFLAGS) -I$(GEN) $< $(BUILD)/lib$(MODEL).a -o $@ $(LDLIBS)

run: $(BUILD)/controller_demo
	$(BUILD)/controller_demo $(INPUT)

rt: $(BUILD)/rt_loop
	$(BUILD)/rt_loop $(INPUT)

bench: $(BUILD)/bench_law
	$(BUILD)/bench_law $(INPUT)

clean:
	rm -f $(PROGRAMS) $(OBJS) $(BUILD)/lib$(MODEL).a

.PHONY: all run rt bench clean
