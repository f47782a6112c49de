// npe_microbench: Google Benchmark binary; the benchmarks live in the other bench_*.cpp.
#include <benchmark/benchmark.h>

BENCHMARK_MAIN();
