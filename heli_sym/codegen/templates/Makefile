# Builds the standalone scenario runner and the shared library from the generated sources.
# Needs only gcc or clang (C99 with GNU C vector extensions) and libm: the generated code has
# no CasADi runtime dependency.
CC ?= cc
# portable default; with gcc or clang the Python side uses (2.5x faster here: the 78 s run in
# 1.15 s against 2.85 s, since the kernels then vectorize with fused multiply-adds):
#   make CFLAGS='-O3 -std=c99 -march=native -ffp-contract=fast -fopenmp-simd -fno-math-errno -fno-trapping-math'
CFLAGS ?= -O3 -std=c99
SRC = closed_loop.c driver.c

all: heli_sim libheli.so

heli_sim: $(SRC) main.c closed_loop.h driver.h scenario.h
	$(CC) $(CFLAGS) -o $@ $(SRC) main.c -lm

libheli.so: $(SRC) closed_loop.h driver.h
	$(CC) $(CFLAGS) -fPIC -shared -o $@ $(SRC) -lm

run: heli_sim
	./heli_sim 78 run.csv

clean:
	rm -f heli_sim libheli.so run.csv

.PHONY: all run clean
