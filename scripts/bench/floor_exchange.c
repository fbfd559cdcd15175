/* The floor of the controller's exchange, in C (scripts/bench/floor.py compiles and runs it).
 *
 * Two processes on one AF_UNIX SOCK_SEQPACKET socketpair. The master wakes at absolute
 * deadlines (clock_nanosleep TIMER_ABSTIME on CLOCK_MONOTONIC), sends SYNC(k) (16 bytes,
 * the size of a localbus record of a 2-byte frame), waits up to `window` for two answer
 * records carrying k (ppoll), then sends a command; the other process blocks in recv and
 * answers each SYNC at once. One line per tick on stdout:
 *   k wake_ns answers_ns got overrun
 *   k wake_ns answers_ns got overrun cmd_ns exec_ns
 * answers_ns: SYNC sent -> second answer read (or the window's end when one is missing);
 * cmd_ns: SYNC sent -> command sent; exec_ns: the master's own work (wake -> SYNC sent,
 * answers -> command sent), without the wait.
 *
 * usage: floor_exchange TICKS PERIOD_US WINDOW_US NICE
 */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void sleep_until(int64_t t) {
    struct timespec ts = {t / 1000000000LL, t % 1000000000LL};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: %s TICKS PERIOD_US WINDOW_US NICE\n", argv[0]);
        return 2;
    }
    long ticks = atol(argv[1]);
    int64_t period = atol(argv[2]) * 1000LL, window = atol(argv[3]) * 1000LL;
    int nice_value = atoi(argv[4]);
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) != 0) {
        perror("socketpair");
        return 1;
    }
    setpriority(PRIO_PROCESS, 0, nice_value);
    pid_t pid = fork();
    if (pid == 0) { /* the drive: answer each SYNC at once */
        close(sv[0]);
        unsigned char buf[64], ans[22];
        for (;;) {
            ssize_t n = recv(sv[1], buf, sizeof buf, 0);
            if (n <= 0) _exit(0);
            /* record: double time, uint32 id (little endian), flags, length, data */
            unsigned id = buf[8] | (buf[9] << 8);
            if (id == 0x80) { /* SYNC: answer with two 8-byte frames carrying its counter */
                memset(ans, 0, sizeof ans);
                memcpy(ans + 20, buf + 14, 2);
                ans[13] = 8;
                ans[8] = 0x80; ans[9] = 0x01; /* 0x180 */
                send(sv[1], ans, sizeof ans, 0);
                ans[8] = 0x81; /* 0x181 */
                send(sv[1], ans, sizeof ans, 0);
            } else if (id == 0x7FF) {
                _exit(0);
            }
        }
    }
    close(sv[1]);
    int s = sv[0];
    unsigned char sync[16], buf[64], cmd[20];
    memset(sync, 0, sizeof sync);
    memset(cmd, 0, sizeof cmd);
    int64_t t0 = now_ns() + 200000000LL; /* 0.2 s: the child is in recv */
    long k = 0;
    int64_t deadline = t0;
    while (k < ticks) {
        sleep_until(deadline);
        int64_t t_wake = now_ns();
        uint16_t counter = (uint16_t)k;
        sync[8] = 0x80; sync[13] = 2;
        memcpy(sync + 14, &counter, 2);
        send(s, sync, sizeof sync, 0);
        int64_t t_sync = now_ns(), end = t_sync + window;
        int got = 0;
        struct pollfd pfd = {s, POLLIN, 0};
        while (got < 2) {
            int64_t left = end - now_ns();
            if (left <= 0) break;
            struct timespec to = {left / 1000000000LL, left % 1000000000LL};
            if (ppoll(&pfd, 1, &to, NULL) <= 0) continue;
            while (got < 2) {
                ssize_t n = recv(s, buf, sizeof buf, MSG_DONTWAIT);
                if (n <= 0) break;
                uint16_t c;
                memcpy(&c, buf + 20, 2);
                if (c == counter) got++;
            }
        }
        int64_t t_ans = now_ns();
        cmd[8] = 0x00; cmd[9] = 0x01; cmd[13] = 6; /* 0x100 */
        memcpy(cmd + 17, &counter, 2);
        int64_t t_cmd = now_ns();
        send(s, cmd, sizeof cmd, 0);
        int64_t t_end = now_ns();
        int overrun = t_end > deadline + period;
        printf("%ld %lld %lld %d %d %lld %lld\n", k, (long long)(t_wake - deadline), (long long)(t_ans - t_sync), got,
               overrun, (long long)(t_cmd - t_sync), (long long)((t_sync - t_wake) + (t_end - t_ans)));
        if (overrun) { /* skip the missed deadlines: no burst */
            int64_t missed = (t_end - deadline) / period;
            k += missed + 1;
            deadline += (missed + 1) * period;
        } else {
            k++;
            deadline += period;
        }
    }
    memset(sync, 0, sizeof sync);
    sync[8] = 0xFF; sync[9] = 0x07;
    send(s, sync, sizeof sync, 0);
    close(s);
    waitpid(pid, NULL, 0);
    return 0;
}
