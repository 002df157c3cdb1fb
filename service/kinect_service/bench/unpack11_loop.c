/* A plain C loop unpacking one 640x480 frame of MSB-first 11-bit pixels, for comparison with numpy.
 * Reads the packed frame from stdin, unpacks it REPEAT times, prints the median ms per frame and a
 * checksum (so the work cannot be optimised away and the result can be checked). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define PIXELS (640 * 480)
#define BYTES (PIXELS * 11 / 8)
#define REPEAT 200

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static void unpack(const uint8_t *in, uint16_t *out) {
    uint32_t acc = 0;
    int bits = 0;
    for (int i = 0, j = 0; i < PIXELS; i++) {
        while (bits < 11) {
            acc = (acc << 8) | in[j++];
            bits += 8;
        }
        bits -= 11;
        out[i] = (acc >> bits) & 0x7FF;
    }
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(void) {
    static uint8_t in[BYTES];
    static uint16_t out[PIXELS];
    static double times[REPEAT];
    if (fread(in, 1, BYTES, stdin) != BYTES) return 1;
    uint64_t sum = 0;
    for (int r = 0; r < REPEAT; r++) {
        double t = now_ms();
        unpack(in, out);
        times[r] = now_ms() - t;
        sum += out[r * 997 % PIXELS];
    }
    qsort(times, REPEAT, sizeof times[0], cmp);
    uint64_t check = 0;
    for (int i = 0; i < PIXELS; i++) check = check * 31 + out[i];
    printf("%.4f %llu %llu\n", times[REPEAT / 2], (unsigned long long)check, (unsigned long long)sum);
    return 0;
}
