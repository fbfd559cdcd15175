/* The C side of stretch.py: sleep to absolute 2 ms deadlines, then WORK_US of float
 * work (calibrated here first), for SECONDS; prints the execution times' summary as JSON.
 * Usage: stretch_work SECONDS WORK_US PERIOD_US NICE */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static volatile double sink;

static void work(long iters) {
    double x = 0.1;
    for (long i = 0; i < iters; i++) x = 0.9 * x + 0.1 * exp(-x * x) * tanh(x);
    sink = x;
}

static int cmp(const void *a, const void *b) {
    double d = *(const double *)a - *(const double *)b;
    return (d > 0) - (d < 0);
}

int main(int argc, char **argv) {
    if (argc < 5) return 2;
    double seconds = atof(argv[1]), work_us = atof(argv[2]), period = atof(argv[3]) * 1e-6;
    setpriority(PRIO_PROCESS, 0, atoi(argv[4]));
    double t = now();
    work(200000);  /* calibration: iterations per microsecond, the median-ish of a warm core */
    long iters = (long)(work_us * 200000 / ((now() - t) * 1e6));
    long n = (long)(seconds / period), k = 0;
    double *ex = malloc(sizeof(double) * n), next = now() + period;
    while (k < n) {
        double d = next - now();
        if (d > 0) {
            struct timespec s = {(time_t)d, (long)((d - (time_t)d) * 1e9)};
            nanosleep(&s, NULL);
        }
        double t0 = now();
        work(iters);
        ex[k++] = now() - t0;
        next += period;
        if (now() > next) next = now() + period;  /* no burst after a stall */
    }
    qsort(ex, n, sizeof(double), cmp);
    int c4 = 0, c6 = 0, c18 = 0;
    for (long i = 0; i < n; i++) {
        c4 += ex[i] > 4e-3;
        c6 += ex[i] > 6e-3;
        c18 += ex[i] > 18e-3;
    }
    printf("{\"ticks\": %ld, \"exec_p50_us\": %.1f, \"exec_p99_us\": %.1f, \"exec_max_ms\": %.2f, "
           "\"exec_gt_4ms\": %d, \"exec_gt_6ms\": %d, \"exec_gt_18ms\": %d}\n",
           n, ex[n / 2] * 1e6, ex[(long)(n * 0.99)] * 1e6, ex[n - 1] * 1e3, c4, c6, c18);
    return 0;
}
