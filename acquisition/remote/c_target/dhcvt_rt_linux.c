/* The C target's real-time loop on Linux (see dhcvt_rt.h): the LinuxCNC / EtherCAT-master pattern.
 *
 * Period thread: next += period; clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, next); then the
 * queued datagrams, the endpoint's pass, and the measurement of this period:
 *     wake-up latency  = time woken − next       (what cyclictest and LinuxCNC's latency test report)
 *     execution time   = time the pass ended − time woken
 *     overrun          = the pass ended after the next period's start (next + period)
 * kept in 1 µs histograms (0..19999 µs, the last bin collecting the rest; no heap) for p50/p99 and as
 * exact maxima. The thread runs SCHED_FIFO when permitted; the memory is locked (mlockall) so that
 * no page fault lands in a period. A thread that wakes more than 100 periods late (the process was
 * stopped) restarts its grid at the current time, counted as an overrun.
 *
 * Network thread (SCHED_FIFO 10 below the period thread when permitted): poll(2) on the socket with a
 * 1 ms time-out; every datagram received goes into the receive queue, every queued datagram out with
 * sendto(2) without blocking (a full socket send buffer keeps it queued until POLLOUT: a blocked send
 * would stop the receiving too). Both queues are lock-free single-producer/
 * single-consumer rings (one index written by each side, acquire/release ordering); a full queue
 * drops the datagram and counts it (the protocol's retransmission covers it, as for a lost datagram).
 *
 * Build with -lpthread. POSIX + Linux (SCHED_FIFO, mlockall); a board port replaces this file. */
#define _GNU_SOURCE

#include "dhcvt_rt.h"

#include <errno.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <time.h>

#define QUEUE_SLOTS 64 /* a power of two */
#define SLOT_BYTES 65536
#define HIST_BINS 20000

typedef struct {
    size_t n;
    struct sockaddr_in addr;
    uint8_t data[SLOT_BYTES];
} slot_t;

typedef struct {
    unsigned head, tail; /* head: written by the producer only, tail: by the consumer only */
    unsigned long dropped;
    slot_t slots[QUEUE_SLOTS];
} spsc_t;

typedef struct {
    unsigned long count, hist[HIST_BINS];
    double max_us;
} histogram_t;

static spsc_t RX, TX;
static histogram_t LATENCY, EXECUTION;
static unsigned long OVERRUNS, PERIODS;
static int STOP, FIFO_ACTIVE, MEMORY_LOCKED, WAS_MEASURING;
static dhcvt_rt_config *CFG;

/* --- single-producer/single-consumer queue ------------------------------------------------ */
static slot_t *spsc_reserve(spsc_t *q) {
    unsigned head = __atomic_load_n(&q->head, __ATOMIC_RELAXED);
    if (head - __atomic_load_n(&q->tail, __ATOMIC_ACQUIRE) >= QUEUE_SLOTS) {
        q->dropped++;
        return NULL;
    }
    return &q->slots[head % QUEUE_SLOTS];
}

static void spsc_publish(spsc_t *q) {
    __atomic_store_n(&q->head, __atomic_load_n(&q->head, __ATOMIC_RELAXED) + 1u, __ATOMIC_RELEASE);
}

static slot_t *spsc_front(spsc_t *q) {
    unsigned tail = __atomic_load_n(&q->tail, __ATOMIC_RELAXED);
    if (tail == __atomic_load_n(&q->head, __ATOMIC_ACQUIRE)) return NULL;
    return &q->slots[tail % QUEUE_SLOTS];
}

static void spsc_pop(spsc_t *q) {
    __atomic_store_n(&q->tail, __atomic_load_n(&q->tail, __ATOMIC_RELAXED) + 1u, __ATOMIC_RELEASE);
}

void dhcvt_rt_send(const struct sockaddr_in *to, const uint8_t *data, size_t n) {
    slot_t *s;
    if (n > SLOT_BYTES || (s = spsc_reserve(&TX)) == NULL) return;
    memcpy(s->data, data, n);
    s->n = n;
    s->addr = *to;
    spsc_publish(&TX);
}

/* --- timing ------------------------------------------------------------------------------- */
static double ts_s(const struct timespec *t) { return (double)t->tv_sec + 1e-9 * (double)t->tv_nsec; }

static void ts_add_ns(struct timespec *t, long ns) {
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) { t->tv_nsec -= 1000000000L; t->tv_sec++; }
}

static void record(histogram_t *h, double us) {
    long bin = us < 0.0 ? 0 : (long)us;
    if (bin >= HIST_BINS) bin = HIST_BINS - 1;
    h->hist[bin]++;
    h->count++;
    if (us > h->max_us) h->max_us = us;
}

static double percentile(const histogram_t *h, double q) {
    unsigned long want = (unsigned long)(q * (double)h->count), seen = 0;
    long i;
    if (h->count == 0) return 0.0;
    if (want >= h->count) want = h->count - 1;
    for (i = 0; i < HIST_BINS; ++i) {
        seen += h->hist[i];
        if (seen > want) return (double)i + 1.0; /* the bin's upper edge: a bound, never an underestimate */
    }
    return (double)HIST_BINS;
}

static void reset_timing(void) {
    memset(&LATENCY, 0, sizeof LATENCY);
    memset(&EXECUTION, 0, sizeof EXECUTION);
    OVERRUNS = PERIODS = 0;
}

int dhcvt_rt_timing_json(char *buf, size_t size) {
    return snprintf(buf, size,
                    "{\"periods\":%lu,\"overruns\":%lu,\"wake_latency_us\":{\"p50\":%.0f,\"p99\":%.0f,\"max\":%.1f},"
                    "\"execution_us\":{\"p50\":%.0f,\"p99\":%.0f,\"max\":%.1f},\"sched_fifo\":%s,\"priority\":%d,"
                    "\"memory_locked\":%s,\"rx_dropped\":%lu,\"tx_dropped\":%lu,\"clock\":\"CLOCK_MONOTONIC, "
                    "clock_nanosleep TIMER_ABSTIME\"}",
                    PERIODS, OVERRUNS, percentile(&LATENCY, 0.5), percentile(&LATENCY, 0.99), LATENCY.max_us,
                    percentile(&EXECUTION, 0.5), percentile(&EXECUTION, 0.99), EXECUTION.max_us,
                    FIFO_ACTIVE ? "true" : "false", FIFO_ACTIVE ? CFG->fifo_priority : 0,
                    MEMORY_LOCKED ? "true" : "false", RX.dropped, TX.dropped);
}

/* --- threads ------------------------------------------------------------------------------ */
static void *period_thread(void *arg) {
    struct timespec next, woke, done;
    const long period_ns = (long)(CFG->period_s * 1e9 + 0.5);
    (void)arg;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!__atomic_load_n(&STOP, __ATOMIC_ACQUIRE)) {
        slot_t *s;
        int n = 0, measuring;
        double late_us;
        ts_add_ns(&next, period_ns);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) == EINTR) {}
        clock_gettime(CLOCK_MONOTONIC, &woke);
        late_us = 1e6 * (ts_s(&woke) - ts_s(&next));
        while (n++ < QUEUE_SLOTS && (s = spsc_front(&RX)) != NULL) {
            CFG->on_datagram(s->data, s->n, &s->addr);
            spsc_pop(&RX);
        }
        CFG->on_pass(ts_s(&next));
        clock_gettime(CLOCK_MONOTONIC, &done);
        measuring = CFG->measuring();
        if (measuring && !WAS_MEASURING) reset_timing(); /* a new run's clock started */
        WAS_MEASURING = measuring;
        if (measuring) {
            PERIODS++;
            record(&LATENCY, late_us);
            record(&EXECUTION, 1e6 * (ts_s(&done) - ts_s(&woke)));
            if (ts_s(&done) > ts_s(&next) + CFG->period_s) OVERRUNS++;
        }
        if (late_us > 100.0 * 1e6 * CFG->period_s) { /* stopped for a while: restart the grid */
            next = woke;
            if (measuring) OVERRUNS++;
        }
        if (CFG->finished()) __atomic_store_n(&STOP, 1, __ATOMIC_RELEASE);
    }
    return NULL;
}

static void *network_thread(void *arg) {
    struct pollfd pfd;
    (void)arg;
    pfd.fd = CFG->sock;
    while (!__atomic_load_n(&STOP, __ATOMIC_ACQUIRE)) {
        slot_t *s;
        int burst;
        pfd.events = (short)(POLLIN | (spsc_front(&TX) != NULL ? POLLOUT : 0));
        if (poll(&pfd, 1, 1) > 0 && (pfd.revents & POLLIN)) {
            for (burst = 0; burst < QUEUE_SLOTS; ++burst) {
                socklen_t alen = sizeof(struct sockaddr_in);
                static uint8_t sink[SLOT_BYTES];
                ssize_t got;
                s = spsc_reserve(&RX);
                got = recvfrom(CFG->sock, s ? s->data : sink, SLOT_BYTES, MSG_DONTWAIT,
                               (struct sockaddr *)(s ? &s->addr : NULL), s ? &alen : NULL);
                if (got < 0) break;
                if (s) {
                    s->n = (size_t)got;
                    spsc_publish(&RX);
                }
            }
        }
        while ((s = spsc_front(&TX)) != NULL) { /* never blocks: a full send buffer waits for POLLOUT */
            if (sendto(CFG->sock, s->data, s->n, MSG_DONTWAIT, (const struct sockaddr *)&s->addr, sizeof s->addr) < 0 &&
                (errno == EAGAIN || errno == EWOULDBLOCK))
                break;
            spsc_pop(&TX); /* sent, or refused for good (the host times out or retransmits) */
        }
    }
    return NULL;
}

void dhcvt_rt_prepare(dhcvt_rt_config *cfg) {
    CFG = cfg;
    if (!cfg->lock_memory) {
        printf("dhcvt_reference_target: memory not locked (--no-mlock)\n");
    } else if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
        MEMORY_LOCKED = 1;
        printf("dhcvt_reference_target: memory locked (mlockall)\n");
    } else {
        printf("dhcvt_reference_target: mlockall not permitted (%s): page faults may delay periods\n",
               strerror(errno));
    }
}

/* pthread_create with SCHED_FIFO at priority; the error number (0: created). */
static int create_fifo(pthread_t *t, void *(*fn)(void *), int priority) {
    pthread_attr_t attr;
    struct sched_param sp;
    int err;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = priority;
    pthread_attr_init(&attr);
    pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
    pthread_attr_setschedpolicy(&attr, SCHED_FIFO);
    pthread_attr_setschedparam(&attr, &sp);
    err = pthread_create(t, &attr, fn, NULL);
    pthread_attr_destroy(&attr);
    return err;
}

int dhcvt_rt_run(dhcvt_rt_config *cfg) {
    pthread_t period, net;
    int err = -1, net_priority = cfg->fifo_priority > 10 ? cfg->fifo_priority - 10 : 1;
    CFG = cfg;
    /* the network thread below the period thread but above normal work, so that set-points reach the
     * period thread on a loaded machine (as a NIC's interrupt thread on a real-time kernel) */
    if (cfg->fifo_priority <= 0 || create_fifo(&net, network_thread, net_priority) != 0) {
        if (pthread_create(&net, NULL, network_thread, NULL) != 0) return -1;
        net_priority = 0;
    }
    if (cfg->fifo_priority > 0) {
        err = create_fifo(&period, period_thread, cfg->fifo_priority);
        if (err == 0) {
            FIFO_ACTIVE = 1;
            printf("dhcvt_reference_target: period thread SCHED_FIFO priority %d, network thread ", cfg->fifo_priority);
            if (net_priority) printf("SCHED_FIFO priority %d\n", net_priority);
            else printf("normal scheduling\n");
        } else {
            printf("dhcvt_reference_target: SCHED_FIFO not permitted (%s): the period thread runs with normal "
                   "scheduling\n", strerror(err));
        }
    } else {
        printf("dhcvt_reference_target: period thread with normal scheduling (--rt-priority 0)\n");
    }
    fflush(stdout);
    if (err != 0 && pthread_create(&period, NULL, period_thread, NULL) != 0) {
        __atomic_store_n(&STOP, 1, __ATOMIC_RELEASE);
        pthread_join(net, NULL);
        return -1;
    }
    pthread_join(period, NULL);
    pthread_join(net, NULL);
    return 0;
}
