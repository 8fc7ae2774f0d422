/* The compiled core of stage 2: one call moves every filament through all the steps
 * between two snapshots (release, wind, buoyancy, random walk, collisions, removal,
 * compaction).  Loaded with ctypes by plumebench/stage2_dispersion/_core.py, which also
 * holds the layout of the structures below (keep the two in step).
 *
 * Why C and not numba here (measured, issue 14): a process that loads numba's runtime and
 * one cached kernel holds ~150 MB more than one that does not; this core keeps a stage 2
 * run at ~60 MB, has nothing to compile on a cold start, and a call costs ~2 us against
 * ~70 us of numba dispatch with nested tuples (half the run time of small plumes).
 *
 * Arithmetic is IEEE double (float for the stored float32 wind, as numba did) with no
 * contraction into fused multiply-adds (-ffp-contract=off in setup.py), so a run's bits do
 * not depend on the CPU's instruction set; exp and log (ziggurat rare paths, Poisson
 * counts) come from the C library.  The model it implements is stated in
 * plumebench/stage2_dispersion/model.py (the tests compare the two); the random streams
 * are those of counter_rng.py (the tests compare them bit for bit).
 *
 * Threads: pb_advance_parallel hands chunks to helper threads of its own (POSIX threads,
 * started on first use, one fewer than asked for: the calling thread works too).  Every
 * thread takes chunk numbers from a shared atomic counter, so a thread slowed by other work
 * simply takes fewer chunks.  Idle helpers sleep on a condition variable; the only polls
 * are bounded (HELPER_POLL, END_POLL: at most 150 us per call), never a spin-wait.
 * The whole call runs without the GIL (ctypes releases it), so a Python signal (Ctrl-C)
 * is handled after the call, never with the state half-moved.
 */
#include <Python.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define FREE 0
#define OBSTACLE 1
#define OUTLET 2
#define INLET 3

#define MOVED 0
#define REMOVED 1

#define OK 0
#define NEED_CAPACITY 1
#define NO_RELEASE_POSITION 2

#define POINT 0
#define SPHERE 1
#define BOX 2

#define MAX_TRIES 10000
#define MAX_CROSSINGS 256
#define ZIG_LAYERS 128
#define POISSON_PART 256.0

/* Everything one run's calls share.  Field order = _core.Model._fields_. */
typedef struct {
    /* flow */
    const float *vel;               /* (n_frames, nx, ny, nz, 4) [m/s]: x, y, z, 0 (16-byte cells) */
    int64_t n_frames, nx, ny, nz;
    const uint8_t *occ;             /* (nx, ny, nz) labels */
    const uint8_t *blocked;         /* 1 = obstacle or outlet */
    const uint8_t *clear;           /* fastest-path reach, 0..2 cells */
    double origin[3];               /* [m] */
    double h, inv_h;                /* cell edge [m], 1/h */
    int64_t trilinear, boundary_removes;
    /* physics */
    double dt, walk_std, gamma;     /* [s], [m], [m^2/s] */
    const double *buoy_coef;        /* (ns,) [m/s per ppm] */
    const double *c0;               /* (ns,) [ppm] */
    const double *sigma0;           /* (ns,) [m] */
    /* sources */
    int64_t n_sources, poisson;
    const int64_t *shape;           /* (ns,) POINT / SPHERE / BOX */
    const double *centre;           /* (ns, 3) [m] */
    const double *radius;           /* (ns,) [m] */
    const double *size;             /* (ns, 3) [m] */
    const double *rate, *start, *stop;  /* (ns,) [1/s], [s], [s] */
    /* counters */
    const uint64_t *keys;           /* (3,) noise, release position, release count */
    double *accumulator;            /* (ns,) */
    int64_t *released, *removed;    /* (ns,) */
    int64_t *clock;                 /* (3,) live, steps taken, filament-steps done */
    /* filaments (capacity cap rows) */
    double *pos;                    /* (cap, 3) [m] */
    int64_t *birth_step, *uid;      /* (cap,) */
    int32_t *src;                   /* (cap,) */
    int64_t cap;
    /* ziggurat tables (counter_rng._ziggurat_tables) */
    const double *zig_x;            /* (129,) */
    const double *zig_ratio;        /* (128,) */
    double zig_r;
} Model;

/* The steps step0 .. step1 - 1 of one call.  Field order = _core.Steps._fields_. */
typedef struct {
    int64_t step0, step1;
    const int64_t *frame0, *frame1;  /* (n,) wind frames of each step */
    const double *weight;            /* (n,) weight on frame1 */
    uint64_t *step_keys;             /* (n,) filled by pb_release */
} Steps;

/* ------------------------------------------------------------------ random streams */
static const uint64_t GOLDEN = 0x9E3779B97F4A7C15ULL;

static inline uint64_t mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* Output i (from 0) of the SplitMix64 stream seeded with key. */
static inline uint64_t stream(uint64_t key, uint64_t i) { return mix64(key + (i + 1) * GOLDEN); }

/* (bits >> 11) < 2^53 is converted through int64_t: exact, and one instruction where the
 * unsigned conversion is several on x86-64. */
static inline double to_uniform(uint64_t bits) { return ((double)(int64_t)(bits >> 11) + 0.5) * 0x1p-53; }

/* The ~1.2 % of normal32 outside a layer's rectangle: wedge test or tail. */
static double normal_rare(const Model *m, uint64_t key, uint64_t first, double u, int64_t i) {
    const double *X = m->zig_x, *ratio = m->zig_ratio, R = m->zig_r;
    uint64_t k = 1;
    for (;;) {
        if (i == 0) {
            for (;;) {
                double x = log(to_uniform(stream(key, first + 3 * k))) / R;
                double y = log(to_uniform(stream(key, first + 3 * k + 3)));
                k += 2;
                if (-2.0 * y >= x * x) return u < 0.0 ? x - R : R - x;
            }
        }
        double x = u * X[i];
        double f0 = exp(-0.5 * (X[i] * X[i] - x * x));
        double f1 = exp(-0.5 * (X[i + 1] * X[i + 1] - x * x));
        if (f1 + to_uniform(stream(key, first + 3 * k)) * (f0 - f1) < 1.0) return x;
        uint64_t bits = stream(key, first + 3 * k + 3);
        k += 2;
        u = 2.0 * to_uniform(bits) - 1.0;
        i = (int64_t)(bits & 127);
        if (fabs(u) < ratio[i]) return u * X[i];
    }
}

static inline double normal32(const Model *m, uint64_t word, uint64_t key, uint64_t a) {
    int64_t i = (int64_t)(word & 127);
    double u = ((double)(int64_t)(word >> 7) + 0.5) * 0x1p-24 - 1.0;
    if (fabs(u) < m->zig_ratio[i]) return u * m->zig_x[i];
    return normal_rare(m, key, a, u, i);
}

/* The three standard normals of filament uid in the step whose noise key is step_key. */
static inline void step_normals(const Model *m, uint64_t step_key, uint64_t uid, double *z) {
    uint64_t w0 = stream(step_key, 2 * uid);
    uint64_t w1 = stream(step_key, 2 * uid + 1);
    z[0] = normal32(m, w0 & 0xFFFFFFFFULL, w0, 0);
    z[1] = normal32(m, w0 >> 32, w0, 1);
    z[2] = normal32(m, w1 & 0xFFFFFFFFULL, w1, 2);
}

static int64_t poisson_from_uniform(double u, double mean) {
    double p = exp(-mean), cdf = p;
    int64_t k = 0;
    while (u > cdf && k < 100000) {
        k += 1;
        p *= mean / (double)k;
        cdf += p;
        if (p == 0.0 && (double)k > mean) break;
    }
    return k;
}

static int64_t poisson_count(uint64_t key, double mean) {
    if (mean <= 0.0) return 0;
    int64_t parts = (int64_t)ceil(mean / POISSON_PART), total = 0;
    for (int64_t j = 0; j < parts; j++)
        total += poisson_from_uniform(to_uniform(stream(key, (uint64_t)j)), mean / (double)parts);
    return total;
}

/* ------------------------------------------------------------------ wind */
static inline int64_t ifloor(double v) { return (int64_t)(v + 1024.0) - 1024; }  /* v > -1024 */
static inline int64_t clampi(int64_t i, int64_t n) { return i < 0 ? 0 : (i > n - 1 ? n - 1 : i); }

/* floor(v) as an integer for |v| < 2^62: floor() itself is a library call on baseline
 * x86-64 (no SSE4.1). */
static inline int64_t floor_int(double v) {
    int64_t i = (int64_t)v;
    return (double)i > v ? i - 1 : i;
}

/* Four floats in one SSE register: a cell's wind (x, y, z, 0) is one 16-byte load and the
 * three components are interpolated at once.  Each lane is the same IEEE float operation
 * as scalar code. */
typedef float v4f __attribute__((vector_size(16)));

static inline v4f load3(const float *p) {
    v4f v;
    memcpy(&v, p, sizeof v);
    return v;
}

static inline v4f lerp(v4f a, v4f b, float w) { return a + w * (b - a); }

/* Trilinear corners along one axis at cell coordinate f (cell centres at whole f): the
 * lower cell clamped into 0..n-1, the step to the upper one (0 at the grid's edge, where
 * the field holds its edge value), and the upper one's weight. */
static inline int64_t corner(double f, int64_t n, int64_t *step, float *w) {
    int64_t i = floor_int(f);
    *w = (float)(f - (double)i);
    int64_t i0 = i < 0 ? 0 : (i > n - 1 ? n - 1 : i);
    *step = (i >= 0 && i < n - 1) ? 1 : 0;
    return i0;
}

/* Wind [m/s] of frame f at cell coordinates g = (x - origin) / h. */
static inline void frame_wind(const Model *m, int64_t f, double gx, double gy, double gz, double *u) {
    const int64_t sk = 4, sj = 4 * m->nz, si = sj * m->ny;
    if (m->trilinear) {
        int64_t di, dj, dk;
        float fx, fy, fz;
        int64_t i0 = corner(gx - 0.5, m->nx, &di, &fx);
        int64_t j0 = corner(gy - 0.5, m->ny, &dj, &fy);
        int64_t k0 = corner(gz - 0.5, m->nz, &dk, &fz);
        const float *p = m->vel + f * si * m->nx + i0 * si + j0 * sj + k0 * sk;
        di *= si; dj *= sj; dk *= sk;
        v4f b0 = lerp(lerp(load3(p), load3(p + di), fx), lerp(load3(p + dj), load3(p + di + dj), fx), fy);
        v4f b1 = lerp(lerp(load3(p + dk), load3(p + di + dk), fx),
                      lerp(load3(p + dj + dk), load3(p + di + dj + dk), fx), fy);
        v4f r = lerp(b0, b1, fz);
        u[0] = (double)r[0]; u[1] = (double)r[1]; u[2] = (double)r[2];
        return;
    }
    const float *p = m->vel + f * si * m->nx + clampi(ifloor(gx), m->nx) * si + clampi(ifloor(gy), m->ny) * sj
                     + clampi(ifloor(gz), m->nz) * sk;
    u[0] = p[0]; u[1] = p[1]; u[2] = p[2];
}

/* Air velocity [m/s] at cell coordinates g, blended between frames f0 and f1 with weight
 * w on f1. */
static inline void wind_at_cell(const Model *m, const double *g, int64_t f0, int64_t f1, double w, double *u) {
    frame_wind(m, f0, g[0], g[1], g[2], u);
    if (w > 0.0) {
        double v[3];
        frame_wind(m, f1, g[0], g[1], g[2], v);
        for (int c = 0; c < 3; c++) u[c] += w * (v[c] - u[c]);
    }
}

/* Cell coordinates g = (p - origin) / h of a point [m]. */
static inline void cell_coords(const Model *m, const double *p, double *g) {
    for (int c = 0; c < 3; c++) g[c] = (p[c] - m->origin[c]) * m->inv_h;
}

/* ------------------------------------------------------------------ collisions */
static inline int64_t at(const Model *m, int64_t i, int64_t j, int64_t k) { return (i * m->ny + j) * m->nz + k; }

/* First face crossing of one axis: parameter t at which a segment of extent d from p in
 * cell i reaches the face ahead (inf when not moving along the axis). */
static inline double first_face(double d, int64_t i, double h, double origin, double p) {
    if (d > 0) return ((double)(i + 1) * h + origin - p) / d;
    if (d < 0) return ((double)i * h + origin - p) / d;
    return INFINITY;
}

/* The general case of move: follow the segment face by face. */
static int move_slow(const Model *m, double *p, double ax, double ay, double az, double rx, double ry, double rz,
                     int64_t ci, int64_t cj, int64_t ck) {
    const double ox = m->origin[0], oy = m->origin[1], oz = m->origin[2], h = m->h;
    double px = p[0], py = p[1], pz = p[2];
    for (int n = 0; n < MAX_CROSSINGS; n++) {
        double dx = ax + rx, dy = ay + ry, dz = az + rz;
        double sx = fmax(first_face(dx, ci, h, ox, px), 0.0);
        double sy = fmax(first_face(dy, cj, h, oy, py), 0.0);
        double sz = fmax(first_face(dz, ck, h, oz, pz), 0.0);
        if (sx >= 1.0 && sy >= 1.0 && sz >= 1.0) {
            px += dx; py += dy; pz += dz;
            break;
        }
        int64_t ni = ci, nj = cj, nk = ck;
        int axis;
        double s;
        if (sx <= sy && sx <= sz) { axis = 0; s = sx; ni += dx > 0.0 ? 1 : -1; }
        else if (sy <= sz) { axis = 1; s = sy; nj += dy > 0.0 ? 1 : -1; }
        else { axis = 2; s = sz; nk += dz > 0.0 ? 1 : -1; }
        int label;
        if (ni < 0 || nj < 0 || nk < 0 || ni >= m->nx || nj >= m->ny || nk >= m->nz) {
            if (m->boundary_removes) { p[0] = px; p[1] = py; p[2] = pz; return REMOVED; }
            label = OBSTACLE;
        } else {
            label = m->occ[at(m, ni, nj, nk)];
        }
        if (label == OUTLET) { p[0] = px; p[1] = py; p[2] = pz; return REMOVED; }
        px += s * dx; py += s * dy; pz += s * dz;
        double r = 1.0 - s;
        ax *= r; ay *= r; az *= r; rx *= r; ry *= r; rz *= r;
        if (label == OBSTACLE) {  /* slide the advective part, reflect the random-walk part */
            if (axis == 0) { ax = 0.0; rx = -rx; }
            else if (axis == 1) { ay = 0.0; ry = -ry; }
            else { az = 0.0; rz = -rz; }
        } else {
            ci = ni; cj = nj; ck = nk;
        }
    }
    /* Clamp into the tracked cell so floor(p) gives it despite rounding on faces. */
    double eps = 1e-7 * h;
    p[0] = fmin(fmax(px, ox + (double)ci * h + eps), ox + (double)(ci + 1) * h - eps);
    p[1] = fmin(fmax(py, oy + (double)cj * h + eps), oy + (double)(cj + 1) * h - eps);
    p[2] = fmin(fmax(pz, oz + (double)ck * h + eps), oz + (double)(ck + 1) * h - eps);
    return MOVED;
}

/* Move a centre p (cell coordinates g) by the advective (a) plus random-walk (r)
 * displacement [m]: see kernels.move for the collision rules.  Returns MOVED or REMOVED;
 * p is updated. */
static inline int move(const Model *m, double *p, const double *g, double ax, double ay, double az, double rx,
                       double ry, double rz) {
    const double ox = m->origin[0], oy = m->origin[1], oz = m->origin[2], h = m->h, inv_h = m->inv_h;
    const int64_t nx = m->nx, ny = m->ny, nz = m->nz;
    double dx = ax + rx, dy = ay + ry, dz = az + rz;
    int64_t ci = clampi(ifloor(g[0]), nx), cj = clampi(ifloor(g[1]), ny), ck = clampi(ifloor(g[2]), nz);
    /* Fastest path: the move stays inside the free block of reach clear[c] around c. */
    double reach = (double)m->clear[at(m, ci, cj, ck)] * h;
    if (reach > 0.0 && fabs(dx) <= reach && fabs(dy) <= reach && fabs(dz) <= reach) {
        p[0] += dx; p[1] += dy; p[2] += dz;
        return MOVED;
    }
    /* Fast path: at most one cell along each axis, no blocked cell in the spanned block. */
    double qx = p[0] + dx, qy = p[1] + dy, qz = p[2] + dz;
    int64_t ti = ifloor((qx - ox) * inv_h), tj = ifloor((qy - oy) * inv_h), tk = ifloor((qz - oz) * inv_h);
    if (llabs(ti - ci) <= 1 && llabs(tj - cj) <= 1 && llabs(tk - ck) <= 1 && 0 <= ti && ti < nx && 0 <= tj
        && tj < ny && 0 <= tk && tk < nz) {
        const uint8_t *b = m->blocked;
        int bad = b[at(m, ci, cj, ck)] | b[at(m, ti, cj, ck)] | b[at(m, ci, tj, ck)] | b[at(m, ti, tj, ck)]
                  | b[at(m, ci, cj, tk)] | b[at(m, ti, cj, tk)] | b[at(m, ci, tj, tk)] | b[at(m, ti, tj, tk)];
        if (!bad) { p[0] = qx; p[1] = qy; p[2] = qz; return MOVED; }
    }
    return move_slow(m, p, ax, ay, az, rx, ry, rz, ci, cj, ck);
}

/* ------------------------------------------------------------------ release */
static int releasable(const Model *m, double x, double y, double z) {
    int64_t i = (int64_t)floor((x - m->origin[0]) / m->h);
    int64_t j = (int64_t)floor((y - m->origin[1]) / m->h);
    int64_t k = (int64_t)floor((z - m->origin[2]) / m->h);
    if (i < 0 || j < 0 || k < 0 || i >= m->nx || j >= m->ny || k >= m->nz) return 0;
    uint8_t label = m->occ[at(m, i, j, k)];
    return label == FREE || label == INLET;
}

/* A uniform point of source s's shape in a free or inlet cell, by rejection; attempt a
 * uses uniforms 3a, 3a+1, 3a+2 of stream key.  Returns 0 when none was found. */
static int release_position(const Model *m, uint64_t key, int64_t s, double *out) {
    const double *c = m->centre + 3 * s, *sz = m->size + 3 * s;
    if (m->shape[s] == POINT) { out[0] = c[0]; out[1] = c[1]; out[2] = c[2]; return 1; }
    for (uint64_t a = 0; a < MAX_TRIES; a++) {
        double u0 = to_uniform(stream(key, 3 * a)), u1 = to_uniform(stream(key, 3 * a + 1));
        double u2 = to_uniform(stream(key, 3 * a + 2));
        double x, y, z;
        if (m->shape[s] == BOX) {
            x = c[0] + (u0 - 0.5) * sz[0]; y = c[1] + (u1 - 0.5) * sz[1]; z = c[2] + (u2 - 0.5) * sz[2];
        } else {  /* sphere: rejection from the enclosing cube */
            double qx = 2.0 * u0 - 1.0, qy = 2.0 * u1 - 1.0, qz = 2.0 * u2 - 1.0;
            if (qx * qx + qy * qy + qz * qz > 1.0) continue;
            x = c[0] + m->radius[s] * qx; y = c[1] + m->radius[s] * qy; z = c[2] + m->radius[s] * qz;
        }
        if (releasable(m, x, y, z)) { out[0] = x; out[1] = y; out[2] = z; return 1; }
    }
    return 0;
}

/* Release the call's filaments after row n (commit 0: only count).  Source s releases in
 * step k (t = k dt) when start <= t < stop (1e-9 dt tolerance): Poisson(rate dt) filaments
 * (count from stream (key 2, k, s)) or the whole part of GADEN's accumulator; filament j
 * of (k, s) is placed from stream (key 1, k, s, j).  Returns the status; *value = rows. */
static int release(Model *m, const Steps *st, int64_t n, int commit, int64_t *value) {
    double acc[m->n_sources > 0 ? m->n_sources : 1];
    uint64_t next_uid = 0;
    for (int64_t s = 0; s < m->n_sources; s++) { acc[s] = m->accumulator[s]; next_uid += (uint64_t)m->released[s]; }
    const double dt = m->dt, tol = 1e-9 * dt;
    for (int64_t step = st->step0; step < st->step1; step++) {
        double t = (double)step * dt;
        uint64_t key_pos = stream(m->keys[1], (uint64_t)step), key_count = stream(m->keys[2], (uint64_t)step);
        for (int64_t s = 0; s < m->n_sources; s++) {
            if (!(m->start[s] - tol <= t && t < m->stop[s] - tol)) continue;
            int64_t k;
            if (m->poisson) {
                k = poisson_count(stream(key_count, (uint64_t)s), m->rate[s] * dt);
            } else {  /* GADEN's accumulator: fractional filaments carry over */
                acc[s] += m->rate[s] * dt;
                k = (int64_t)floor(acc[s] + 1e-9);
                acc[s] -= (double)k;
            }
            if (!commit) { n += k; continue; }
            uint64_t key_src = stream(key_pos, (uint64_t)s);
            for (int64_t j = 0; j < k; j++) {
                double *p = m->pos + 3 * n;
                if (!release_position(m, stream(key_src, (uint64_t)j), s, p)) { *value = s; return NO_RELEASE_POSITION; }
                m->birth_step[n] = step;
                m->src[n] = (int32_t)s;
                m->uid[n] = (int64_t)next_uid++;
                n++;
            }
            m->released[s] += k;
        }
    }
    if (commit)
        for (int64_t s = 0; s < m->n_sources; s++) m->accumulator[s] = acc[s];
    *value = n;
    return OK;
}

/* Release (count, check capacity, commit) and fill the step keys.  *value: the row count
 * (OK), the rows needed (NEED_CAPACITY) or the source (NO_RELEASE_POSITION). */
static int pb_release(Model *m, Steps *st, int64_t n, int64_t *value) {
    int64_t total;
    release(m, st, n, 0, &total);
    if (total > m->cap) { *value = total; return NEED_CAPACITY; }
    int status = release(m, st, n, 1, value);
    if (status != OK) return status;
    for (int64_t j = 0; j < st->step1 - st->step0; j++) st->step_keys[j] = stream(m->keys[0], (uint64_t)(st->step0 + j));
    return OK;
}

/* ------------------------------------------------------------------ the update */
/* One filament (centre p, source s, birth step born, uid me) through the call's steps
 * from its birth step on; p is updated.  Returns MOVED or REMOVED; *work counts its
 * filament-steps (the step it is removed in included). */
static inline int move_filament(const Model *m, const Steps *st, double *p, int32_t s, int64_t born, uint64_t me,
                                int64_t *work) {
    const double dt = m->dt, walk_std = m->walk_std;
    const double bc = m->buoy_coef[s], sg0 = m->sigma0[s], c0 = m->c0[s];
    for (int64_t step = born > st->step0 ? born : st->step0; step < st->step1; step++) {
        int64_t j = step - st->step0;
        *work += 1;
        double g[3], u[3];
        cell_coords(m, p, g);
        wind_at_cell(m, g, st->frame0[j], st->frame1[j], st->weight[j], u);
        if (bc != 0.0) {  /* GADEN's law, from the filament's centre concentration */
            double sig2 = sg0 * sg0 + m->gamma * ((double)(step - born) * dt);
            u[2] += bc * c0 * (sg0 * sg0 * sg0) / (sig2 * sqrt(sig2));
        }
        double r[3] = {0.0, 0.0, 0.0};
        if (walk_std > 0.0) {
            step_normals(m, st->step_keys[j], me, r);
            r[0] *= walk_std; r[1] *= walk_std; r[2] *= walk_std;
        }
        if (move(m, p, g, u[0] * dt, u[1] * dt, u[2] * dt, r[0], r[1], r[2]) == REMOVED) return REMOVED;
    }
    return MOVED;
}

/* Row i's result: a survivor goes to row *alive (compaction in place, keeping release
 * order; *alive <= i, so no unread row is overwritten), a removal is counted. */
static inline void keep_or_count(const Model *m, int64_t i, const double *p, int status, int64_t *alive,
                                 int64_t *removed) {
    if (status == REMOVED) { removed[m->src[i]] += 1; return; }
    int64_t a = *alive;
    m->pos[3 * a] = p[0]; m->pos[3 * a + 1] = p[1]; m->pos[3 * a + 2] = p[2];
    if (a != i) {
        m->birth_step[a] = m->birth_step[i];
        m->src[a] = m->src[i];
        m->uid[a] = m->uid[i];
    }
    *alive = a + 1;
}

/* Rows lo:hi one filament at a time, survivors compacted from row *alive on; *work counts
 * the filament-steps. */
static inline void move_rows_one_by_one(const Model *m, const Steps *st, int64_t lo, int64_t hi, int64_t *alive,
                                        int64_t *work, int64_t *removed) {
    for (int64_t i = lo; i < hi; i++) {
        double p[3] = {m->pos[3 * i], m->pos[3 * i + 1], m->pos[3 * i + 2]};
        int status = move_filament(m, st, p, m->src[i], m->birth_step[i], (uint64_t)m->uid[i], work);
        keep_or_count(m, i, p, status, alive, removed);
    }
}

/* Move rows lo:hi through the call's steps (each from its birth step on), one filament
 * at a time; survivors are compacted to lo:end in order, removals counted per source in
 * removed (ns,). */
static void move_rows_scalar(const Model *shared, const Steps *st, int64_t lo, int64_t hi, int64_t *end,
                             int64_t *work_out, int64_t *removed) {
    /* A private copy: stores into the filament arrays cannot alias it, so the compiler
     * keeps the grid constants in registers instead of reloading them after each store. */
    const Model local = *shared;
    const Model *m = &local;
    int64_t alive = lo, work = 0;
    move_rows_one_by_one(m, st, lo, hi, &alive, &work, removed);
    *end = alive;
    *work_out = work;
}

/* ------------------------------------------------------------------ the update, 8 at a time */
/* On CPUs with AVX-512 (F, DQ, VL) eight filaments move through each step together, one
 * per lane; on CPUs with AVX2 but no AVX-512 (AMD Zen 2/3, most Intel client chips) the
 * AVX2 variant below moves the same blocks four lanes at a time.  Every lane does the very
 * IEEE operations of move_filament in the same order (no fused multiply-adds:
 * -ffp-contract=off, and neither target enables "fma"; floor and truncation by roundscale
 * or round_pd, exact), and whatever leaves the common path - a normal outside its
 * ziggurat rectangle, a move that is not inside its cell's clear block - is finished by
 * the scalar code of that very lane.  So every path gives the same bits (the tests compare
 * each level this CPU has with the scalar path), and the scalar path stays the statement
 * of the update.  pb_set_simd(level) picks the level (0 scalar, 1 AVX2, 2 AVX-512, each at
 * most what the CPU has); PLUMEBENCH_SIMD=0 in the environment starts with the scalar
 * path, PLUMEBENCH_SIMD=1 with at most AVX2.
 *
 * Shape (each step measured on the reference case, 1 thread, interleaved in one process):
 * 8 lanes alone were 1.4x faster than scalar; a block of 64 rows taking each step
 * together, so that the CPU overlaps eight independent lane groups instead of waiting on
 * one group's gathers, gained 10 %; leaving the rare normals (~2.8 % of them, with exp
 * calls) and the slow moves to lists worked through after each vector pass, so that their
 * unpredictable branches no longer discard vector work in flight, another 9 %: ~1.9x in
 * all.  A corner's x and y are one 64-bit gather (4 % over three 32-bit ones).
 *
 * The AVX2 variant keeps that shape (the same Block, lists and scalar finishing; each
 * 8-lane group is two 4-lane halves) and does without what AVX-512 adds: compare results
 * and _mm256_movemask_pd instead of mask registers, blends instead of masked stores, a
 * scalar loop over the mask bits instead of compress-store, SplitMix64's 64-bit multiplies
 * from 32-bit ones (_mm256_mul_epu32, exact mod 2^64), int32 conversions where AVX-512
 * converts int64 (the ziggurat's word >> 7 < 2^25) and the 2^52 + 2^51 trick for a
 * filament's age (exact below 2^51 steps). */
#if (defined(__x86_64__) || defined(__i386__)) && defined(__GNUC__) && !defined(__clang__)
#define PB_HAVE_SIMD 1
#include <immintrin.h>

#define SIMD_SCALAR 0
#define SIMD_AVX2 1
#define SIMD_AVX512 2
static int simd_level = -1;  /* -1: not decided yet; else the level in force */

/* The best level this CPU has. */
static int simd_best(void) {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl"))
        return SIMD_AVX512;
    return __builtin_cpu_supports("avx2") ? SIMD_AVX2 : SIMD_SCALAR;
}

/* Use level `want` (0 scalar, 1 AVX2, 2 AVX-512; at most what the CPU has), or ask (-1);
 * returns the level now in force.  First decided by PLUMEBENCH_SIMD: 0 scalar, 1 at most
 * AVX2, anything else (or unset) the best the CPU has. */
int pb_set_simd(int want) {
    if (simd_level < 0 && want < 0) {
        const char *env = getenv("PLUMEBENCH_SIMD");
        want = env == NULL ? SIMD_AVX512 : (strcmp(env, "0") == 0 ? SIMD_SCALAR : (strcmp(env, "1") == 0 ? SIMD_AVX2 : SIMD_AVX512));
    }
    if (want >= 0) {
        const int best = simd_best();
        simd_level = want < best ? want : best;
    }
    return simd_level;
}

/* The level for this model: the vector paths cover trilinear wind on grids whose cell
 * indices fit in 32 bits. */
static inline int simd_usable(const Model *m) {
    const int level = pb_set_simd(-1);
    return m->trilinear && m->nx * m->ny * m->nz * 4 < (int64_t)INT32_MAX ? level : SIMD_SCALAR;
}

/* A block of up to BLOCK_LANES rows in vector form while the call's steps run (SoA, one
 * array per quantity). */
#define BLOCK_LANES 64
typedef struct {
    double x[BLOCK_LANES], y[BLOCK_LANES], z[BLOCK_LANES];  /* centres [m] */
    double bc[BLOCK_LANES], c0[BLOCK_LANES], sg0[BLOCK_LANES];  /* the sources' constants */
    int64_t born[BLOCK_LANES];
    uint64_t base0[BLOCK_LANES];  /* (2 uid + 1) G: stream(key, 2 uid) = mix64(key + base0) */
    uint64_t w[2][BLOCK_LANES];   /* this step's two stream words */
    double normal[3][BLOCK_LANES];  /* this step's standard normals */
    double g[3][BLOCK_LANES], a[3][BLOCK_LANES], r[3][BLOCK_LANES];  /* for move() of slow lanes */
    int64_t list[3 * BLOCK_LANES];  /* lanes (and axes) left to the scalar code */
    int status[BLOCK_LANES];
    uint8_t live[BLOCK_LANES / 8], act[BLOCK_LANES / 8];  /* bit l of [b]: lane 8 b + l */
} Block;

/* The scalar parts every vector level shares. */

/* normal32's other branch, as step_normals has it, for the listed 4 lane + axis. */
static inline void block_rare_normals(const Model *m, Block *B, int listed) {
    for (int e = 0; e < listed; e++) {
        const int q = (int)(B->list[e] >> 2), a = (int)(B->list[e] & 3);
        const uint64_t key = B->w[a == 2][q];
        const uint64_t word = a == 0 ? key & 0xFFFFFFFFULL : (a == 1 ? key >> 32 : key & 0xFFFFFFFFULL);
        const double u = ((double)(int64_t)(word >> 7) + 0.5) * 0x1p-24 - 1.0;
        B->normal[a][q] = normal_rare(m, key, (uint64_t)a, u, (int64_t)(word & 127));
    }
}

/* The rest of move() for the listed lanes. */
static inline void block_slow_moves(const Model *m, Block *B, int listed) {
    for (int e = 0; e < listed; e++) {
        const int q = (int)B->list[e];
        double p[3] = {B->x[q], B->y[q], B->z[q]}, g[3] = {B->g[0][q], B->g[1][q], B->g[2][q]};
        B->status[q] = move(m, p, g, B->a[0][q], B->a[1][q], B->a[2][q], B->r[0][q], B->r[1][q], B->r[2][q]);
        B->x[q] = p[0]; B->y[q] = p[1]; B->z[q] = p[2];
        if (B->status[q] == REMOVED) B->live[q / 8] &= (uint8_t)~(1u << (q % 8));
    }
}

/* One step of a block (nb groups of 8 lanes) on one vector level, with that level's grid
 * constants; returns the filament-steps done. */
typedef int (*BlockStep)(const Model *m, const Steps *st, const void *grid, Block *B, int nb, int64_t step,
                         int any_buoyant);

/* As move_rows_scalar, in blocks of BLOCK_LANES rows that take each step together (one
 * block's lanes independent of each other, so the CPU overlaps them); the last
 * hi - lo mod 8 rows one by one.  Inlined into each level's caller, so that block_step is
 * a direct call there and is itself inlined (as it was measured). */
static inline __attribute__((always_inline)) void move_rows_blocks(const Model *shared, const Steps *st, int64_t lo, int64_t hi, int64_t *end,
                             int64_t *work_out, int64_t *removed, BlockStep block_step, const void *grid) {
    const Model local = *shared;
    const Model *m = &local;
    int64_t alive = lo, work = 0;
    Block B;
    int64_t i = lo;
    while (hi - i >= 8) {
        const int n = hi - i >= BLOCK_LANES ? BLOCK_LANES : (int)((hi - i) & ~(int64_t)7), nb = n / 8;
        int64_t first = st->step1;
        int any_buoyant = 0;
        for (int l = 0; l < n; l++) {
            const int64_t row = i + l;
            B.x[l] = m->pos[3 * row]; B.y[l] = m->pos[3 * row + 1]; B.z[l] = m->pos[3 * row + 2];
            const int32_t s = m->src[row];
            B.bc[l] = m->buoy_coef[s]; B.c0[l] = m->c0[s]; B.sg0[l] = m->sigma0[s];
            any_buoyant |= B.bc[l] != 0.0;
            B.born[l] = m->birth_step[row];
            if (B.born[l] < first) first = B.born[l];
            B.base0[l] = (2 * (uint64_t)m->uid[row] + 1) * GOLDEN;
            B.status[l] = MOVED;
        }
        for (int b = 0; b < nb; b++) B.live[b] = 0xFF;
        for (int64_t step = first > st->step0 ? first : st->step0; step < st->step1; step++)
            work += block_step(m, st, grid, &B, nb, step, any_buoyant);
        for (int l = 0; l < n; l++) {
            const double p[3] = {B.x[l], B.y[l], B.z[l]};
            keep_or_count(m, i + l, p, B.status[l], &alive, removed);
        }
        i += n;
    }
    move_rows_one_by_one(m, st, i, hi, &alive, &work, removed);
    *end = alive;
    *work_out = work;
}

/* The clear mask is read as the aligned 32-bit word holding each cell's byte (an aligned
 * word never crosses a page, so the bytes around the array are never a fault): the words'
 * base and the byte offset of cell 0 in them. */
static inline const int *clear_words(const Model *m, int32_t *shift) {
    const uintptr_t clear_addr = (uintptr_t)m->clear;
    *shift = (int32_t)(clear_addr & 3);
    return (const int *)(clear_addr & ~(uintptr_t)3);
}

/* ---------------- AVX-512: 8 lanes per group */
#define SIMD __attribute__((target("avx512f,avx512dq,avx512vl,avx2")))

SIMD static inline __m512d v_floor(__m512d v) { return _mm512_roundscale_pd(v, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC); }
SIMD static inline __m512d v_trunc(__m512d v) { return _mm512_roundscale_pd(v, _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC); }
/* i < 0 ? 0 : (i > n - 1 ? n - 1 : i) on whole numbers held as doubles (a NaN gives 0:
 * max/min return their second operand then). */
SIMD static inline __m512d v_clamp(__m512d i, __m512d top) {
    return _mm512_min_pd(_mm512_max_pd(i, _mm512_setzero_pd()), top);
}

SIMD static inline __m512i v_mix64(__m512i z) {
    z = _mm512_mullo_epi64(_mm512_xor_si512(z, _mm512_srli_epi64(z, 30)), _mm512_set1_epi64((long long)0xBF58476D1CE4E5B9ULL));
    z = _mm512_mullo_epi64(_mm512_xor_si512(z, _mm512_srli_epi64(z, 27)), _mm512_set1_epi64((long long)0x94D049BB133111EBULL));
    return _mm512_xor_si512(z, _mm512_srli_epi64(z, 31));
}

/* normal32 of eight 32-bit words (in 64-bit lanes) where u falls inside the layer's
 * rectangle; *outside gets the lanes that need normal_rare. */
SIMD static inline __m512d v_normal32(const Model *m, __m512i word, __mmask8 *outside) {
    const __m512i idx = _mm512_and_si512(word, _mm512_set1_epi64(127));
    __m512d u = _mm512_cvtepi64_pd(_mm512_srli_epi64(word, 7));
    u = _mm512_sub_pd(_mm512_mul_pd(_mm512_add_pd(u, _mm512_set1_pd(0.5)), _mm512_set1_pd(0x1p-24)), _mm512_set1_pd(1.0));
    const __m512d ratio = _mm512_i64gather_pd(idx, m->zig_ratio, 8);
    *outside = _mm512_cmp_pd_mask(_mm512_abs_pd(u), ratio, _CMP_NLT_UQ);
    return _mm512_mul_pd(u, _mm512_i64gather_pd(idx, m->zig_x, 8));
}

/* Trilinear corner along one axis for eight cell coordinates f: as corner(). */
SIMD static inline __m256i v_corner(__m512d f, int64_t n, int32_t stride, __m256i *step, __m256 *w) {
    const __m512d i = v_floor(f);
    *w = _mm512_cvtpd_ps(_mm512_sub_pd(f, i));
    const __m512d top = _mm512_set1_pd((double)(n - 1));
    __mmask8 inner = _mm512_cmp_pd_mask(i, _mm512_setzero_pd(), _CMP_GE_OQ) & _mm512_cmp_pd_mask(i, top, _CMP_LT_OQ);
    *step = _mm256_maskz_mov_epi32(inner, _mm256_set1_epi32(stride));
    return _mm256_mullo_epi32(_mm512_cvttpd_epi32(v_clamp(i, top)), _mm256_set1_epi32(stride));
}

SIMD static inline __m256 v_lerp(__m256 a, __m256 b, __m256 w) { return _mm256_add_ps(a, _mm256_mul_ps(w, _mm256_sub_ps(b, a))); }

/* frame_wind's trilinear value of one frame (cells from base) at the eight lanes: corner
 * offsets o + {0, di} + {0, dj} + {0, dk} [floats], weights fx, fy, fz; u[3] [m/s].  A
 * corner's x and y are one 64-bit gather, z another. */
SIMD static inline void v_trilinear(const float *base, __m256i o, __m256i di, __m256i dj, __m256i dk, __m256 fx,
                                    __m256 fy, __m256 fz, __m512d *u) {
    __m256 c[3][8];
    for (int k = 0; k < 8; k++) {
        __m256i off = o;
        if (k & 1) off = _mm256_add_epi32(off, di);
        if (k & 2) off = _mm256_add_epi32(off, dj);
        if (k & 4) off = _mm256_add_epi32(off, dk);
        const __m512i xy = _mm512_i32gather_epi64(off, (const long long *)base, 4);
        c[0][k] = _mm256_castsi256_ps(_mm512_cvtepi64_epi32(xy));
        c[1][k] = _mm256_castsi256_ps(_mm512_cvtepi64_epi32(_mm512_srli_epi64(xy, 32)));
        c[2][k] = _mm256_i32gather_ps(base + 2, off, 4);
    }
    for (int a = 0; a < 3; a++) {  /* corner k = i + 2 j + 4 k: as frame_wind's b0, b1, r */
        const __m256 *v = c[a];
        __m256 b0 = v_lerp(v_lerp(v[0], v[1], fx), v_lerp(v[2], v[3], fx), fy);
        __m256 b1 = v_lerp(v_lerp(v[4], v[5], fx), v_lerp(v[6], v[7], fx), fy);
        u[a] = _mm512_cvtps_pd(v_lerp(b0, b1, fz));
    }
}

/* wind_at_cell for eight lanes at cell coordinates (gx, gy, gz): u[3] [m/s]. */
SIMD static inline void v_wind(const Model *m, __m512d gx, __m512d gy, __m512d gz, int64_t f0, int64_t f1,
                               double weight, __m512d *u) {
    const int32_t sj = (int32_t)(4 * m->nz), si = (int32_t)(4 * m->nz * m->ny);
    __m256i di, dj, dk;
    __m256 fx, fy, fz;
    const __m512d half = _mm512_set1_pd(0.5);
    __m256i o = v_corner(_mm512_sub_pd(gx, half), m->nx, si, &di, &fx);
    o = _mm256_add_epi32(o, v_corner(_mm512_sub_pd(gy, half), m->ny, sj, &dj, &fy));
    o = _mm256_add_epi32(o, v_corner(_mm512_sub_pd(gz, half), m->nz, 4, &dk, &fz));
    const int64_t frame = 4 * m->nx * m->ny * m->nz;
    v_trilinear(m->vel + f0 * frame, o, di, dj, dk, fx, fy, fz, u);
    if (weight > 0.0) {
        __m512d v[3];
        v_trilinear(m->vel + f1 * frame, o, di, dj, dk, fx, fy, fz, v);
        for (int c = 0; c < 3; c++) u[c] = _mm512_add_pd(u[c], _mm512_mul_pd(_mm512_set1_pd(weight), _mm512_sub_pd(v[c], u[c])));
    }
}


/* Grid constants of the vector step, set once per call. */
typedef struct {
    __m512d ox, oy, oz, inv_h, h, dt, tx, ty, tz;
    __m256i ny, nz, clear_shift;
    const int *clear_words;
} VGrid;

/* The standard normals of step `step` for lanes 8b .. 8b + 7 (the active ones: born by
 * then and not removed): into B->normal, except those outside their ziggurat rectangle,
 * appended to B->list as 4 lane + axis.  Returns the new list length. */
SIMD static inline int v_normals(const Model *m, const Steps *st, Block *B, int b, int64_t step, int listed) {
    const int l0 = 8 * b;
    const __m512i key = _mm512_set1_epi64((long long)st->step_keys[step - st->step0]);
    const __m512i k0 = _mm512_add_epi64(key, _mm512_loadu_si512(B->base0 + l0));
    const __m512i w0 = v_mix64(k0), w1 = v_mix64(_mm512_add_epi64(k0, _mm512_set1_epi64((long long)GOLDEN)));
    _mm512_storeu_si512(B->w[0] + l0, w0);
    _mm512_storeu_si512(B->w[1] + l0, w1);
    const __m512i low = _mm512_set1_epi64(0xFFFFFFFFLL);
    const __m512i words[3] = {_mm512_and_si512(w0, low), _mm512_srli_epi64(w0, 32), _mm512_and_si512(w1, low)};
    const __m512i lane4 = _mm512_slli_epi64(_mm512_add_epi64(_mm512_set1_epi64(l0), _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0)), 2);
    for (int a = 0; a < 3; a++) {
        __mmask8 outside;
        _mm512_storeu_pd(B->normal[a] + l0, v_normal32(m, words[a], &outside));
        outside &= B->act[b];
        _mm512_mask_compressstoreu_epi64(B->list + listed, outside, _mm512_add_epi64(lane4, _mm512_set1_epi64(a)));
        listed += __builtin_popcount(outside);
    }
    return listed;
}

/* Step `step` (index j of the call) for the active lanes 8b .. 8b + 7 after their normals:
 * wind, buoyancy, the move's fastest path; the other moves are appended to B->list.
 * Returns the new list length. */
SIMD static inline int v_move(const Model *m, const Steps *st, const VGrid *vg, Block *B, int b, int64_t step,
                              int any_buoyant, int listed) {
    const int l0 = 8 * b;
    const int64_t j = step - st->step0;
    const __mmask8 act = B->act[b];
    const __m512d x = _mm512_loadu_pd(B->x + l0), y = _mm512_loadu_pd(B->y + l0), z = _mm512_loadu_pd(B->z + l0);
    const __m512d gx = _mm512_mul_pd(_mm512_sub_pd(x, vg->ox), vg->inv_h);
    const __m512d gy = _mm512_mul_pd(_mm512_sub_pd(y, vg->oy), vg->inv_h);
    const __m512d gz = _mm512_mul_pd(_mm512_sub_pd(z, vg->oz), vg->inv_h);
    __m512d u[3];
    v_wind(m, gx, gy, gz, st->frame0[j], st->frame1[j], st->weight[j], u);
    if (any_buoyant) {
        const __m512i vborn = _mm512_loadu_si512(B->born + l0);
        const __m512d vs = _mm512_loadu_pd(B->sg0 + l0), vb = _mm512_loadu_pd(B->bc + l0);
        const __m512d age = _mm512_cvtepi64_pd(_mm512_sub_epi64(_mm512_set1_epi64(step), vborn));
        const __m512d sig2 = _mm512_add_pd(_mm512_mul_pd(vs, vs),
                                           _mm512_mul_pd(_mm512_set1_pd(m->gamma), _mm512_mul_pd(age, vg->dt)));
        const __m512d num = _mm512_mul_pd(_mm512_mul_pd(vb, _mm512_loadu_pd(B->c0 + l0)), _mm512_mul_pd(_mm512_mul_pd(vs, vs), vs));
        const __m512d lift = _mm512_div_pd(num, _mm512_mul_pd(sig2, _mm512_sqrt_pd(sig2)));
        const __mmask8 buoyant = _mm512_cmp_pd_mask(vb, _mm512_setzero_pd(), _CMP_NEQ_UQ);
        u[2] = _mm512_mask_add_pd(u[2], buoyant, u[2], lift);
    }
    __m512d r[3] = {_mm512_setzero_pd(), _mm512_setzero_pd(), _mm512_setzero_pd()};
    if (m->walk_std > 0.0) {
        const __m512d ws = _mm512_set1_pd(m->walk_std);
        for (int a = 0; a < 3; a++) r[a] = _mm512_mul_pd(_mm512_loadu_pd(B->normal[a] + l0), ws);
    }
    const __m512d ax = _mm512_mul_pd(u[0], vg->dt), ay = _mm512_mul_pd(u[1], vg->dt), az = _mm512_mul_pd(u[2], vg->dt);
    const __m512d dx = _mm512_add_pd(ax, r[0]), dy = _mm512_add_pd(ay, r[1]), dz = _mm512_add_pd(az, r[2]);
    /* move()'s fastest path: the cell by ifloor and clampi, its clear reach */
    const __m512d off1024 = _mm512_set1_pd(1024.0);
    const __m512d fci = v_clamp(_mm512_sub_pd(v_trunc(_mm512_add_pd(gx, off1024)), off1024), vg->tx);
    const __m512d fcj = v_clamp(_mm512_sub_pd(v_trunc(_mm512_add_pd(gy, off1024)), off1024), vg->ty);
    const __m512d fck = v_clamp(_mm512_sub_pd(v_trunc(_mm512_add_pd(gz, off1024)), off1024), vg->tz);
    __m256i cell = _mm256_add_epi32(_mm256_mullo_epi32(_mm512_cvttpd_epi32(fci), vg->ny), _mm512_cvttpd_epi32(fcj));
    cell = _mm256_add_epi32(_mm256_mullo_epi32(cell, vg->nz), _mm512_cvttpd_epi32(fck));
    const __m256i byte = _mm256_add_epi32(cell, vg->clear_shift);
    __m256i word = _mm256_i32gather_epi32(vg->clear_words, _mm256_srli_epi32(byte, 2), 4);
    word = _mm256_and_si256(_mm256_srlv_epi32(word, _mm256_slli_epi32(_mm256_and_si256(byte, _mm256_set1_epi32(3)), 3)),
                            _mm256_set1_epi32(0xFF));
    const __m512d reach = _mm512_mul_pd(_mm512_cvtepi32_pd(word), vg->h);
    __mmask8 fast = _mm512_cmp_pd_mask(reach, _mm512_setzero_pd(), _CMP_GT_OQ);
    fast &= _mm512_cmp_pd_mask(_mm512_abs_pd(dx), reach, _CMP_LE_OQ);
    fast &= _mm512_cmp_pd_mask(_mm512_abs_pd(dy), reach, _CMP_LE_OQ);
    fast &= _mm512_cmp_pd_mask(_mm512_abs_pd(dz), reach, _CMP_LE_OQ);
    fast &= act;
    _mm512_mask_storeu_pd(B->x + l0, fast, _mm512_add_pd(x, dx));
    _mm512_mask_storeu_pd(B->y + l0, fast, _mm512_add_pd(y, dy));
    _mm512_mask_storeu_pd(B->z + l0, fast, _mm512_add_pd(z, dz));
    const __mmask8 slow = act & ~fast;
    _mm512_storeu_pd(B->g[0] + l0, gx); _mm512_storeu_pd(B->g[1] + l0, gy); _mm512_storeu_pd(B->g[2] + l0, gz);
    _mm512_storeu_pd(B->a[0] + l0, ax); _mm512_storeu_pd(B->a[1] + l0, ay); _mm512_storeu_pd(B->a[2] + l0, az);
    _mm512_storeu_pd(B->r[0] + l0, r[0]); _mm512_storeu_pd(B->r[1] + l0, r[1]); _mm512_storeu_pd(B->r[2] + l0, r[2]);
    const __m512i lanes = _mm512_add_epi64(_mm512_set1_epi64(l0), _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0));
    _mm512_mask_compressstoreu_epi64(B->list + listed, slow, lanes);
    return listed + __builtin_popcount(slow);
}

/* One step of the block: normals (vector), the rare ones (scalar), wind and fastest moves
 * (vector), the other moves (scalar).  Returns the filament-steps done. */
SIMD static int v_block_step(const Model *m, const Steps *st, const void *grid, Block *B, int nb, int64_t step,
                             int any_buoyant) {
    const VGrid *vg = grid;
    int done = 0, listed = 0;
    const __m512i now = _mm512_set1_epi64(step);
    for (int b = 0; b < nb; b++) {
        B->act[b] = B->live[b] & _mm512_cmp_epi64_mask(_mm512_loadu_si512(B->born + 8 * b), now, _MM_CMPINT_LE);
        done += __builtin_popcount(B->act[b]);
    }
    if (done == 0) return 0;
    if (m->walk_std > 0.0) {
        for (int b = 0; b < nb; b++)
            if (B->act[b]) listed = v_normals(m, st, B, b, step, listed);
        block_rare_normals(m, B, listed);
    }
    listed = 0;
    for (int b = 0; b < nb; b++)
        if (B->act[b]) listed = v_move(m, st, vg, B, b, step, any_buoyant, listed);
    block_slow_moves(m, B, listed);
    return done;
}

/* move_rows_blocks with eight lanes per group. */
SIMD static void move_rows_avx512(const Model *m, const Steps *st, int64_t lo, int64_t hi, int64_t *end,
                                  int64_t *work_out, int64_t *removed) {
    VGrid vg;
    vg.ox = _mm512_set1_pd(m->origin[0]); vg.oy = _mm512_set1_pd(m->origin[1]); vg.oz = _mm512_set1_pd(m->origin[2]);
    vg.inv_h = _mm512_set1_pd(m->inv_h); vg.h = _mm512_set1_pd(m->h); vg.dt = _mm512_set1_pd(m->dt);
    vg.tx = _mm512_set1_pd((double)(m->nx - 1)); vg.ty = _mm512_set1_pd((double)(m->ny - 1));
    vg.tz = _mm512_set1_pd((double)(m->nz - 1));
    vg.ny = _mm256_set1_epi32((int32_t)m->ny); vg.nz = _mm256_set1_epi32((int32_t)m->nz);
    int32_t shift;
    vg.clear_words = clear_words(m, &shift);
    vg.clear_shift = _mm256_set1_epi32(shift);
    move_rows_blocks(m, st, lo, hi, end, work_out, removed, v_block_step, &vg);
}

/* ---------------- AVX2: 4 lanes per group (each 8-lane group of the block in two halves) */
#define AVX2 __attribute__((target("avx2")))

AVX2 static inline __m256d y_abs(__m256d v) { return _mm256_and_pd(v, _mm256_castsi256_pd(_mm256_set1_epi64x(INT64_MAX))); }
/* As v_clamp (a NaN gives 0). */
AVX2 static inline __m256d y_clamp(__m256d i, __m256d top) {
    return _mm256_min_pd(_mm256_max_pd(i, _mm256_setzero_pd()), top);
}
/* All-ones in the 64-bit lanes whose bit is set in bits (bit l: lane l). */
AVX2 static inline __m256d y_lanes(int bits) {
    const __m256i bit = _mm256_setr_epi64x(1, 2, 4, 8);
    return _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(_mm256_set1_epi64x(bits), bit), bit));
}
/* The low 32 bits of the four 64-bit lanes in the low half, the high 32 bits in the high half. */
AVX2 static inline __m256i y_split32(__m256i v) {
    return _mm256_permutevar8x32_epi32(v, _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7));
}
/* Append lane + first of each set bit to the list. */
static inline int append_bits(int64_t *list, int listed, unsigned bits, int64_t first, int64_t scale) {
    for (; bits; bits &= bits - 1) list[listed++] = first + scale * __builtin_ctz(bits);
    return listed;
}

/* z * c mod 2^64 for the constant c = chi 2^32 + clo: lo lo + (hi lo + lo hi) 2^32. */
AVX2 static inline __m256i y_mul64(__m256i z, uint64_t c) {
    const __m256i clo = _mm256_set1_epi64x((long long)(c & 0xFFFFFFFFULL)), chi = _mm256_set1_epi64x((long long)(c >> 32));
    const __m256i cross = _mm256_add_epi64(_mm256_mul_epu32(_mm256_srli_epi64(z, 32), clo), _mm256_mul_epu32(z, chi));
    return _mm256_add_epi64(_mm256_mul_epu32(z, clo), _mm256_slli_epi64(cross, 32));
}

AVX2 static inline __m256i y_mix64(__m256i z) {
    z = y_mul64(_mm256_xor_si256(z, _mm256_srli_epi64(z, 30)), 0xBF58476D1CE4E5B9ULL);
    z = y_mul64(_mm256_xor_si256(z, _mm256_srli_epi64(z, 27)), 0x94D049BB133111EBULL);
    return _mm256_xor_si256(z, _mm256_srli_epi64(z, 31));
}

/* normal32 of four 32-bit words where u falls inside the layer's rectangle; *outside gets
 * the lanes (bits) that need normal_rare. */
AVX2 static inline __m256d y_normal32(const Model *m, __m128i word, int *outside) {
    const __m128i idx = _mm_and_si128(word, _mm_set1_epi32(127));
    __m256d u = _mm256_cvtepi32_pd(_mm_srli_epi32(word, 7));  /* < 2^25: exact through int32 */
    u = _mm256_sub_pd(_mm256_mul_pd(_mm256_add_pd(u, _mm256_set1_pd(0.5)), _mm256_set1_pd(0x1p-24)), _mm256_set1_pd(1.0));
    const __m256d ratio = _mm256_i32gather_pd(m->zig_ratio, idx, 8);
    *outside = _mm256_movemask_pd(_mm256_cmp_pd(y_abs(u), ratio, _CMP_NLT_UQ));
    return _mm256_mul_pd(u, _mm256_i32gather_pd(m->zig_x, idx, 8));
}

/* Trilinear corner along one axis for four cell coordinates f: as corner(). */
AVX2 static inline __m128i y_corner(__m256d f, int64_t n, int32_t stride, __m128i *step, __m128 *w) {
    const __m256d i = _mm256_round_pd(f, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
    *w = _mm256_cvtpd_ps(_mm256_sub_pd(f, i));
    const __m256d top = _mm256_set1_pd((double)(n - 1));
    const __m256d inner = _mm256_and_pd(_mm256_cmp_pd(i, _mm256_setzero_pd(), _CMP_GE_OQ), _mm256_cmp_pd(i, top, _CMP_LT_OQ));
    *step = _mm256_cvttpd_epi32(_mm256_and_pd(inner, _mm256_set1_pd((double)stride)));
    return _mm_mullo_epi32(_mm256_cvttpd_epi32(y_clamp(i, top)), _mm_set1_epi32(stride));
}

AVX2 static inline __m128 y_lerp(__m128 a, __m128 b, __m128 w) { return _mm_add_ps(a, _mm_mul_ps(w, _mm_sub_ps(b, a))); }

/* As v_trilinear for four lanes. */
AVX2 static inline void y_trilinear(const float *base, __m128i o, __m128i di, __m128i dj, __m128i dk, __m128 fx,
                                    __m128 fy, __m128 fz, __m256d *u) {
    __m128 c[3][8];
    for (int k = 0; k < 8; k++) {
        __m128i off = o;
        if (k & 1) off = _mm_add_epi32(off, di);
        if (k & 2) off = _mm_add_epi32(off, dj);
        if (k & 4) off = _mm_add_epi32(off, dk);
        const __m256i xy = y_split32(_mm256_i32gather_epi64((const long long *)base, off, 4));
        c[0][k] = _mm_castsi128_ps(_mm256_castsi256_si128(xy));
        c[1][k] = _mm_castsi128_ps(_mm256_extracti128_si256(xy, 1));
        c[2][k] = _mm_i32gather_ps(base + 2, off, 4);
    }
    for (int a = 0; a < 3; a++) {
        const __m128 *v = c[a];
        __m128 b0 = y_lerp(y_lerp(v[0], v[1], fx), y_lerp(v[2], v[3], fx), fy);
        __m128 b1 = y_lerp(y_lerp(v[4], v[5], fx), y_lerp(v[6], v[7], fx), fy);
        u[a] = _mm256_cvtps_pd(y_lerp(b0, b1, fz));
    }
}

/* As v_wind for four lanes. */
AVX2 static inline void y_wind(const Model *m, __m256d gx, __m256d gy, __m256d gz, int64_t f0, int64_t f1,
                               double weight, __m256d *u) {
    const int32_t sj = (int32_t)(4 * m->nz), si = (int32_t)(4 * m->nz * m->ny);
    __m128i di, dj, dk;
    __m128 fx, fy, fz;
    const __m256d half = _mm256_set1_pd(0.5);
    __m128i o = y_corner(_mm256_sub_pd(gx, half), m->nx, si, &di, &fx);
    o = _mm_add_epi32(o, y_corner(_mm256_sub_pd(gy, half), m->ny, sj, &dj, &fy));
    o = _mm_add_epi32(o, y_corner(_mm256_sub_pd(gz, half), m->nz, 4, &dk, &fz));
    const int64_t frame = 4 * m->nx * m->ny * m->nz;
    y_trilinear(m->vel + f0 * frame, o, di, dj, dk, fx, fy, fz, u);
    if (weight > 0.0) {
        __m256d v[3];
        y_trilinear(m->vel + f1 * frame, o, di, dj, dk, fx, fy, fz, v);
        for (int c = 0; c < 3; c++) u[c] = _mm256_add_pd(u[c], _mm256_mul_pd(_mm256_set1_pd(weight), _mm256_sub_pd(v[c], u[c])));
    }
}

/* Grid constants of the AVX2 step, set once per call. */
typedef struct {
    __m256d ox, oy, oz, inv_h, h, dt, tx, ty, tz;
    __m128i ny, nz, clear_shift;
    const int *clear_words;
} YGrid;

/* As v_normals for lanes 8b .. 8b + 7, four at a time. */
AVX2 static inline int y_normals(const Model *m, const Steps *st, Block *B, int b, int64_t step, int listed) {
    const __m256i key = _mm256_set1_epi64x((long long)st->step_keys[step - st->step0]);
    for (int l0 = 8 * b; l0 < 8 * b + 8; l0 += 4) {
        const int act = (B->act[b] >> (l0 & 4)) & 15;
        if (!act) continue;
        const __m256i k0 = _mm256_add_epi64(key, _mm256_loadu_si256((const __m256i *)(B->base0 + l0)));
        const __m256i w0 = y_mix64(k0), w1 = y_mix64(_mm256_add_epi64(k0, _mm256_set1_epi64x((long long)GOLDEN)));
        _mm256_storeu_si256((__m256i *)(B->w[0] + l0), w0);
        _mm256_storeu_si256((__m256i *)(B->w[1] + l0), w1);
        const __m256i s0 = y_split32(w0), s1 = y_split32(w1);
        const __m128i words[3] = {_mm256_castsi256_si128(s0), _mm256_extracti128_si256(s0, 1), _mm256_castsi256_si128(s1)};
        for (int a = 0; a < 3; a++) {
            int outside;
            _mm256_storeu_pd(B->normal[a] + l0, y_normal32(m, words[a], &outside));
            listed = append_bits(B->list, listed, (unsigned)(outside & act), 4 * l0 + a, 4);
        }
    }
    return listed;
}

/* As v_move for the active lanes among l0 .. l0 + 3 (bits act). */
AVX2 static inline int y_move(const Model *m, const Steps *st, const YGrid *vg, Block *B, int l0, int act,
                              int64_t step, int any_buoyant, int listed) {
    const int64_t j = step - st->step0;
    const __m256d x = _mm256_loadu_pd(B->x + l0), y = _mm256_loadu_pd(B->y + l0), z = _mm256_loadu_pd(B->z + l0);
    const __m256d gx = _mm256_mul_pd(_mm256_sub_pd(x, vg->ox), vg->inv_h);
    const __m256d gy = _mm256_mul_pd(_mm256_sub_pd(y, vg->oy), vg->inv_h);
    const __m256d gz = _mm256_mul_pd(_mm256_sub_pd(z, vg->oz), vg->inv_h);
    __m256d u[3];
    y_wind(m, gx, gy, gz, st->frame0[j], st->frame1[j], st->weight[j], u);
    if (any_buoyant) {
        /* step - born as a double: exact for |age| < 2^51 (added to 2^52 + 2^51's bits) */
        const __m256d magic = _mm256_set1_pd(0x1.8p52);
        const __m256i vage = _mm256_sub_epi64(_mm256_set1_epi64x(step), _mm256_loadu_si256((const __m256i *)(B->born + l0)));
        const __m256d age = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_add_epi64(vage, _mm256_castpd_si256(magic))), magic);
        const __m256d vs = _mm256_loadu_pd(B->sg0 + l0), vb = _mm256_loadu_pd(B->bc + l0);
        const __m256d sig2 = _mm256_add_pd(_mm256_mul_pd(vs, vs),
                                           _mm256_mul_pd(_mm256_set1_pd(m->gamma), _mm256_mul_pd(age, vg->dt)));
        const __m256d num = _mm256_mul_pd(_mm256_mul_pd(vb, _mm256_loadu_pd(B->c0 + l0)), _mm256_mul_pd(_mm256_mul_pd(vs, vs), vs));
        const __m256d lift = _mm256_div_pd(num, _mm256_mul_pd(sig2, _mm256_sqrt_pd(sig2)));
        const __m256d buoyant = _mm256_cmp_pd(vb, _mm256_setzero_pd(), _CMP_NEQ_UQ);
        u[2] = _mm256_blendv_pd(u[2], _mm256_add_pd(u[2], lift), buoyant);
    }
    __m256d r[3] = {_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd()};
    if (m->walk_std > 0.0) {
        const __m256d ws = _mm256_set1_pd(m->walk_std);
        for (int a = 0; a < 3; a++) r[a] = _mm256_mul_pd(_mm256_loadu_pd(B->normal[a] + l0), ws);
    }
    const __m256d ax = _mm256_mul_pd(u[0], vg->dt), ay = _mm256_mul_pd(u[1], vg->dt), az = _mm256_mul_pd(u[2], vg->dt);
    const __m256d dx = _mm256_add_pd(ax, r[0]), dy = _mm256_add_pd(ay, r[1]), dz = _mm256_add_pd(az, r[2]);
    /* move()'s fastest path: the cell by ifloor and clampi, its clear reach */
    const __m256d off1024 = _mm256_set1_pd(1024.0);
    const int trunc = _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC;
    const __m256d fci = y_clamp(_mm256_sub_pd(_mm256_round_pd(_mm256_add_pd(gx, off1024), trunc), off1024), vg->tx);
    const __m256d fcj = y_clamp(_mm256_sub_pd(_mm256_round_pd(_mm256_add_pd(gy, off1024), trunc), off1024), vg->ty);
    const __m256d fck = y_clamp(_mm256_sub_pd(_mm256_round_pd(_mm256_add_pd(gz, off1024), trunc), off1024), vg->tz);
    __m128i cell = _mm_add_epi32(_mm_mullo_epi32(_mm256_cvttpd_epi32(fci), vg->ny), _mm256_cvttpd_epi32(fcj));
    cell = _mm_add_epi32(_mm_mullo_epi32(cell, vg->nz), _mm256_cvttpd_epi32(fck));
    const __m128i byte = _mm_add_epi32(cell, vg->clear_shift);
    __m128i word = _mm_i32gather_epi32(vg->clear_words, _mm_srli_epi32(byte, 2), 4);
    word = _mm_and_si128(_mm_srlv_epi32(word, _mm_slli_epi32(_mm_and_si128(byte, _mm_set1_epi32(3)), 3)), _mm_set1_epi32(0xFF));
    const __m256d reach = _mm256_mul_pd(_mm256_cvtepi32_pd(word), vg->h);
    __m256d fast = _mm256_and_pd(_mm256_cmp_pd(reach, _mm256_setzero_pd(), _CMP_GT_OQ), y_lanes(act));
    fast = _mm256_and_pd(fast, _mm256_cmp_pd(y_abs(dx), reach, _CMP_LE_OQ));
    fast = _mm256_and_pd(fast, _mm256_cmp_pd(y_abs(dy), reach, _CMP_LE_OQ));
    fast = _mm256_and_pd(fast, _mm256_cmp_pd(y_abs(dz), reach, _CMP_LE_OQ));
    _mm256_storeu_pd(B->x + l0, _mm256_blendv_pd(x, _mm256_add_pd(x, dx), fast));
    _mm256_storeu_pd(B->y + l0, _mm256_blendv_pd(y, _mm256_add_pd(y, dy), fast));
    _mm256_storeu_pd(B->z + l0, _mm256_blendv_pd(z, _mm256_add_pd(z, dz), fast));
    _mm256_storeu_pd(B->g[0] + l0, gx); _mm256_storeu_pd(B->g[1] + l0, gy); _mm256_storeu_pd(B->g[2] + l0, gz);
    _mm256_storeu_pd(B->a[0] + l0, ax); _mm256_storeu_pd(B->a[1] + l0, ay); _mm256_storeu_pd(B->a[2] + l0, az);
    _mm256_storeu_pd(B->r[0] + l0, r[0]); _mm256_storeu_pd(B->r[1] + l0, r[1]); _mm256_storeu_pd(B->r[2] + l0, r[2]);
    return append_bits(B->list, listed, (unsigned)(act & ~_mm256_movemask_pd(fast)), l0, 1);
}

/* As v_block_step, four lanes at a time. */
AVX2 static int y_block_step(const Model *m, const Steps *st, const void *grid, Block *B, int nb, int64_t step,
                             int any_buoyant) {
    const YGrid *vg = grid;
    int done = 0, listed = 0;
    const __m256i now = _mm256_set1_epi64x(step);
    for (int b = 0; b < nb; b++) {
        const __m256i lo = _mm256_loadu_si256((const __m256i *)(B->born + 8 * b));
        const __m256i hi = _mm256_loadu_si256((const __m256i *)(B->born + 8 * b + 4));
        const int later = _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpgt_epi64(lo, now)))
                          | _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpgt_epi64(hi, now))) << 4;
        B->act[b] = B->live[b] & (uint8_t)~later;
        done += __builtin_popcount(B->act[b]);
    }
    if (done == 0) return 0;
    if (m->walk_std > 0.0) {
        for (int b = 0; b < nb; b++)
            if (B->act[b]) listed = y_normals(m, st, B, b, step, listed);
        block_rare_normals(m, B, listed);
    }
    listed = 0;
    for (int b = 0; b < nb; b++)
        for (int h = 0; h < 8; h += 4) {
            const int act = (B->act[b] >> h) & 15;
            if (act) listed = y_move(m, st, vg, B, 8 * b + h, act, step, any_buoyant, listed);
        }
    block_slow_moves(m, B, listed);
    return done;
}

/* move_rows_blocks with four lanes per group. */
AVX2 static void move_rows_avx2(const Model *m, const Steps *st, int64_t lo, int64_t hi, int64_t *end,
                                int64_t *work_out, int64_t *removed) {
    YGrid vg;
    vg.ox = _mm256_set1_pd(m->origin[0]); vg.oy = _mm256_set1_pd(m->origin[1]); vg.oz = _mm256_set1_pd(m->origin[2]);
    vg.inv_h = _mm256_set1_pd(m->inv_h); vg.h = _mm256_set1_pd(m->h); vg.dt = _mm256_set1_pd(m->dt);
    vg.tx = _mm256_set1_pd((double)(m->nx - 1)); vg.ty = _mm256_set1_pd((double)(m->ny - 1));
    vg.tz = _mm256_set1_pd((double)(m->nz - 1));
    vg.ny = _mm_set1_epi32((int32_t)m->ny); vg.nz = _mm_set1_epi32((int32_t)m->nz);
    int32_t shift;
    vg.clear_words = clear_words(m, &shift);
    vg.clear_shift = _mm_set1_epi32(shift);
    move_rows_blocks(m, st, lo, hi, end, work_out, removed, y_block_step, &vg);
}
#else
#define PB_HAVE_SIMD 0
int pb_set_simd(int want) { (void)want; return 0; }
#endif

/* The rows' update on the fastest path this CPU and model allow (same bits on each). */
static void move_rows(const Model *m, const Steps *st, int64_t lo, int64_t hi, int64_t *end, int64_t *work_out,
                      int64_t *removed) {
#if PB_HAVE_SIMD
    switch (simd_usable(m)) {
    case SIMD_AVX512: move_rows_avx512(m, st, lo, hi, end, work_out, removed); return;
    case SIMD_AVX2: move_rows_avx2(m, st, lo, hi, end, work_out, removed); return;
    default: break;
    }
#endif
    move_rows_scalar(m, st, lo, hi, end, work_out, removed);
}

/* Move chunks of rows 0:total taken from *next_chunk (atomically) until none is left.
 * Chunk c holds rows [c total / n_chunks, (c + 1) total / n_chunks); ends, work (n_chunks,)
 * and removed (n_chunks, ns) get its results.  Any thread may take any chunk: every draw
 * is addressed by the filament's uid, so the result does not depend on it. */
static void pb_move_chunks(const Model *m, const Steps *st, int64_t total, int64_t n_chunks, int64_t *next_chunk,
                    int64_t *ends, int64_t *work, int64_t *removed) {
    for (;;) {
        int64_t c = __atomic_fetch_add(next_chunk, 1, __ATOMIC_RELAXED);
        if (c >= n_chunks) return;
        move_rows(m, st, c * total / n_chunks, (c + 1) * total / n_chunks, ends + c, work + c,
                  removed + c * m->n_sources);
    }
}

/* Close the gaps between chunks (in release order), add up the counts, write the clock.
 * Returns the live filaments. */
static int64_t pb_finish(Model *m, const Steps *st, int64_t total, int64_t n_chunks, const int64_t *ends,
                  const int64_t *work, const int64_t *removed) {
    int64_t alive = ends[0];
    for (int64_t c = 1; c < n_chunks; c++) {
        int64_t lo = c * total / n_chunks, k = ends[c] - lo;
        if (alive != lo && k > 0) {
            memmove(m->pos + 3 * alive, m->pos + 3 * lo, (size_t)(3 * k) * sizeof(double));
            memmove(m->birth_step + alive, m->birth_step + lo, (size_t)k * sizeof(int64_t));
            memmove(m->src + alive, m->src + lo, (size_t)k * sizeof(int32_t));
            memmove(m->uid + alive, m->uid + lo, (size_t)k * sizeof(int64_t));
        }
        alive += k;
    }
    for (int64_t c = 0; c < n_chunks; c++) {
        for (int64_t s = 0; s < m->n_sources; s++) m->removed[s] += removed[c * m->n_sources + s];
        m->clock[2] += work[c];
    }
    m->clock[0] = alive;
    m->clock[1] = st->step1;
    return alive;
}

/* One call on the calling thread: release, move, finish.  *value as pb_release, the live
 * filaments when OK.  scratch: (2 + ns,) int64 (zeroed here). */
int pb_advance_serial(Model *m, Steps *st, int64_t n, int64_t *value, int64_t *scratch) {
    int status = pb_release(m, st, n, value);
    if (status != OK) return status;
    memset(scratch, 0, (size_t)(2 + m->n_sources) * sizeof(int64_t));
    int64_t total = *value, next = 0;
    pb_move_chunks(m, st, total, 1, &next, scratch, scratch + 1, scratch + 2);
    *value = pb_finish(m, st, total, 1, scratch, scratch + 1, scratch + 2);
    return OK;
}

/* ------------------------------------------------------------------ helper threads */
#define MAX_HELPERS 63

/* One job at a time: the chunks of one call.  Helpers wait for a new generation, work if
 * their index is below `active`, and the last to finish signals `done`. */
static struct {
    pthread_mutex_t call;            /* held for a whole parallel call */
    pthread_mutex_t mu;
    pthread_cond_t go, done;
    int started, active, remaining;
    uint64_t generation;
    uint64_t start_generation[MAX_HELPERS];  /* the generation each helper was started in */
    const Model *m;
    const Steps *st;
    int64_t total, n_chunks, next;
    int64_t *ends, *work, *removed;
} pool = {.call = PTHREAD_MUTEX_INITIALIZER, .mu = PTHREAD_MUTEX_INITIALIZER, .go = PTHREAD_COND_INITIALIZER,
          .done = PTHREAD_COND_INITIALIZER};

#if defined(__x86_64__) || defined(__i386__)
#define CPU_RELAX() __builtin_ia32_pause()
#elif defined(__aarch64__)
#define CPU_RELAX() __asm__ __volatile__("yield")
#else
#define CPU_RELAX() ((void)0)
#endif

static double now(void);
/* A helper that finished a call polls this long [s] for the next one before it sleeps:
 * waking a sleeping thread takes ~40-90 us on this kind of virtual machine (measured), and
 * calls follow each other within a few us when no snapshot is written.  Bounded, so an
 * idle or descheduled run costs at most this much CPU per call (measured: 2 threads
 * 1.39-1.59x faster than 1 without the poll, 1.55-1.84x with it, interleaved in one
 * process). */
#define HELPER_POLL 100e-6
static void *helper_main(void *arg) {
    const int index = (int)(intptr_t)arg;
    pthread_mutex_lock(&pool.mu);
    uint64_t seen = pool.start_generation[index];  /* the job it was started for is newer */
    for (;;) {
        if (pool.generation == seen) {  /* poll a moment for the next call, then sleep */
            pthread_mutex_unlock(&pool.mu);
            double until = now() + HELPER_POLL;
            while (__atomic_load_n(&pool.generation, __ATOMIC_ACQUIRE) == seen && now() < until)
                for (int k = 0; k < 32; k++) CPU_RELAX();
            pthread_mutex_lock(&pool.mu);
        }
        while (pool.generation == seen) pthread_cond_wait(&pool.go, &pool.mu);
        seen = pool.generation;
        if (index >= pool.active) continue;
        pthread_mutex_unlock(&pool.mu);
        pb_move_chunks(pool.m, pool.st, pool.total, pool.n_chunks, &pool.next, pool.ends, pool.work, pool.removed);
        pthread_mutex_lock(&pool.mu);
        if (__atomic_sub_fetch(&pool.remaining, 1, __ATOMIC_RELEASE) == 0) pthread_cond_signal(&pool.done);
    }
    return NULL;
}


/* Seconds on the monotonic clock. */
static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Wait for the helpers of the current call.  A sleeping thread takes ~40 us to wake on
 * this kind of virtual machine (measured), so the caller first polls for at most
 * END_POLL seconds (about one chunk's work): it never polls longer, so a helper that
 * was descheduled costs at most that much CPU before the caller sleeps. */
#define END_POLL 50e-6
static void wait_for_helpers(void) {
    double until = now() + END_POLL;
    while (__atomic_load_n(&pool.remaining, __ATOMIC_ACQUIRE) > 0 && now() < until) {
        for (int k = 0; k < 32; k++) CPU_RELAX();
    }
    pthread_mutex_lock(&pool.mu);
    while (pool.remaining > 0) pthread_cond_wait(&pool.done, &pool.mu);
    pthread_mutex_unlock(&pool.mu);
}

/* Start helpers up to `want` (with pool.mu held).  Returns how many are running.  (After
 * a fork the child has none of the parent's threads: reset_after_fork sets started to 0,
 * so its first parallel call starts its own.) */
static int ensure_helpers(int want) {
    while (pool.started < want && pool.started < MAX_HELPERS) {
        pthread_t tid;
        pthread_attr_t attr;
        pthread_attr_init(&attr);
        pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
        pool.start_generation[pool.started] = pool.generation;
        int failed = pthread_create(&tid, &attr, helper_main, (void *)(intptr_t)pool.started);
        pthread_attr_destroy(&attr);
        if (failed) break;
        pool.started++;
    }
    return pool.started < want ? pool.started : want;
}

static void reset_after_fork(void) {
    /* The child of a fork may inherit these locked by a thread it does not have. */
    pthread_mutex_init(&pool.call, NULL);
    pthread_mutex_init(&pool.mu, NULL);
    pthread_cond_init(&pool.go, NULL);
    pthread_cond_init(&pool.done, NULL);
    pool.started = 0;
}

static pthread_once_t fork_hook = PTHREAD_ONCE_INIT;
static void install_fork_hook(void) { pthread_atfork(NULL, NULL, reset_after_fork); }

/* One call with `threads` threads (this one and threads - 1 helpers): release, move the
 * chunks (n_chunks, scratch as pb_advance_serial's, per chunk: ends, work (n_chunks,),
 * removed (n_chunks, ns) zeros), finish.  *value as pb_advance_serial.  Another thread
 * already in a parallel call makes this one run on the calling thread alone (same result). */
int pb_advance_parallel(Model *m, Steps *st, int64_t n, int64_t threads, int64_t n_chunks, int64_t *value,
                        int64_t *ends, int64_t *work, int64_t *removed) {
    int status = pb_release(m, st, n, value);
    if (status != OK) return status;
    int64_t total = *value, next = 0;
    pthread_once(&fork_hook, install_fork_hook);
    if (threads < 2 || pthread_mutex_trylock(&pool.call) != 0) {
        pb_move_chunks(m, st, total, n_chunks, &next, ends, work, removed);
        *value = pb_finish(m, st, total, n_chunks, ends, work, removed);
        return OK;
    }
    pthread_mutex_lock(&pool.mu);
    int helpers = ensure_helpers((int)(threads - 1));
    pool.m = m; pool.st = st; pool.total = total; pool.n_chunks = n_chunks; pool.next = 0;
    pool.ends = ends; pool.work = work; pool.removed = removed;
    pool.active = helpers;
    pool.remaining = helpers;
    __atomic_add_fetch(&pool.generation, 1, __ATOMIC_RELEASE);
    pthread_cond_broadcast(&pool.go);
    pthread_mutex_unlock(&pool.mu);
    pb_move_chunks(m, st, total, n_chunks, &pool.next, ends, work, removed);
    wait_for_helpers();
    pthread_mutex_unlock(&pool.call);
    *value = pb_finish(m, st, total, n_chunks, ends, work, removed);
    return OK;
}

/* ------------------------------------------------------------------ single moves (tests) */
int pb_move_one(const Model *m, double *p, const double *a, const double *r) {
    double g[3];
    cell_coords(m, p, g);
    return move(m, p, g, a[0], a[1], a[2], r[0], r[1], r[2]);
}

void pb_wind_at(const Model *m, const double *p, int64_t f0, int64_t f1, double w, double *u) {
    double g[3];
    cell_coords(m, p, g);
    wind_at_cell(m, g, f0, f1, w, u);
}

void pb_step_normals(const Model *m, uint64_t step_key, const uint64_t *uids, int64_t n, double *out) {
    for (int64_t i = 0; i < n; i++) step_normals(m, step_key, uids[i], out + 3 * i);
}

int64_t pb_poisson_count(uint64_t key, double mean) { return poisson_count(key, mean); }

/* ------------------------------------------------------------------ output packing */
static inline uint32_t fbits(float f) { uint32_t b; memcpy(&b, &f, 4); return b; }
static inline float bitsf(uint32_t b) { float f; memcpy(&f, &b, 4); return f; }

/* Filaments as the file stores them: out (n, 5) float32 = x, y, z, sigma, source; with
 * drop_bits > 0 x, y, z and sigma are rounded to 23 - drop_bits mantissa bits (to
 * nearest, ties to even) without moving a centre into another cell. */
void pb_pack_output(const double *pos, const int64_t *birth_step, const int32_t *src, int64_t n, int64_t step,
                    double dt, const double *sigma0, double gamma, const double *origin, double h,
                    int64_t drop_bits, float *out) {
    uint32_t unit = drop_bits > 0 ? (uint32_t)1 << drop_bits : 1u;
    uint32_t mask = ~(unit - 1u), half = unit >> 1;
    for (int64_t i = 0; i < n; i++) {
        int32_t s = src[i];
        float *o = out + 5 * i;
        for (int a = 0; a < 3; a++) {
            double v = pos[3 * i + a];
            double cell_ = floor((v - origin[a]) / h);
            uint32_t b = fbits((float)v);
            if (drop_bits > 0) b = (b + half - 1u + ((b >> drop_bits) & 1u)) & mask;
            if (floor(((double)bitsf(b) - origin[a]) / h) != cell_) {
                /* Rounding crossed a cell face: the nearest representable value on the
                 * filament's side (the cell is far wider than the quantum). */
                double best = INFINITY;
                uint32_t cands[4] = {b - unit, b + unit, b - 2u * unit, b + 2u * unit}, pick = b;
                for (int q = 0; q < 4; q++) {
                    double val = (double)bitsf(cands[q]);
                    if (floor((val - origin[a]) / h) == cell_ && fabs(val - v) < best) { best = fabs(val - v); pick = cands[q]; }
                }
                b = pick;
            }
            o[a] = bitsf(b);
        }
        double sig = sqrt(sigma0[s] * sigma0[s] + gamma * ((double)(step - birth_step[i]) * dt));
        uint32_t b = fbits((float)sig);
        if (drop_bits > 0) b = (b + half - 1u + ((b >> drop_bits) & 1u)) & mask;
        o[3] = bitsf(b);
        o[4] = (float)s;
    }
}

/* ------------------------------------------------------------------ module */
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, .m_name = "_filament_core",
                                    .m_doc = "Stage 2's compiled filament core (called through ctypes).",
                                    .m_size = -1};

PyMODINIT_FUNC PyInit__filament_core(void) { return PyModule_Create(&module); }
