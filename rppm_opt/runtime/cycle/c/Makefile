# Timing harness of the generated control cycle (see main.c).
CC ?= cc
CFLAGS ?= -O2

cycle_harness: main.c cycle.c cycle.h inputs.h
	$(CC) $(CFLAGS) -o $@ main.c cycle.c -lm

run: cycle_harness
	./cycle_harness

clean:
	rm -f cycle_harness

.PHONY: run clean
