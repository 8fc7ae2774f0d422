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
/* Move rows lo:hi through the call's steps (each from its birth step on); survivors are
 * compacted to lo:end in order, removals counted per source in removed (ns,). */
static void move_rows(const Model *shared, const Steps *st, int64_t lo, int64_t hi, int64_t *end,
                      int64_t *work_out, int64_t *removed) {
    /* A private copy: stores into the filament arrays cannot alias it, so the compiler
     * keeps the grid constants in registers instead of reloading them after each store. */
    const Model local = *shared;
    const Model *m = &local;
    int64_t alive = lo, work = 0;
    const double dt = m->dt, walk_std = m->walk_std;
    for (int64_t i = lo; i < hi; i++) {
        double p[3] = {m->pos[3 * i], m->pos[3 * i + 1], m->pos[3 * i + 2]};
        int32_t s = m->src[i];
        int64_t born = m->birth_step[i];
        uint64_t me = (uint64_t)m->uid[i];
        int status = MOVED;
        const double bc = m->buoy_coef[s], sg0 = m->sigma0[s], c0 = m->c0[s];
        for (int64_t step = born > st->step0 ? born : st->step0; step < st->step1; step++) {
            int64_t j = step - st->step0;
            work++;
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
            status = move(m, p, g, u[0] * dt, u[1] * dt, u[2] * dt, r[0], r[1], r[2]);
            if (status == REMOVED) break;
        }
        if (status == REMOVED) { removed[s] += 1; continue; }
        m->pos[3 * alive] = p[0]; m->pos[3 * alive + 1] = p[1]; m->pos[3 * alive + 2] = p[2];
        if (alive != i) {  /* compact in place, keeping release order */
            m->birth_step[alive] = born;
            m->src[alive] = s;
            m->uid[alive] = m->uid[i];
        }
        alive++;
    }
    *end = alive;
    *work_out = work;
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
