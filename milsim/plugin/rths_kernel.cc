// milsim.plugin._rths: the vectorised vRTHS loop of milsim/rths_batch.py over its ticks in one call.
//
// N benchmark runs (plants, controllers, noise seeds) step together, as milsim.rths_batch.simulate_many's
// numpy loop steps them: per tick the load cell's force w (its converter, its delay as a ring buffer), the
// measured displacement z1m, the numerical substructure, the prefilter and its D/A, the error's A/D and the
// PI, the demand's converter, the plant's exact block (x, F_act), the load cell's force from the Derivative
// blocks or the actuator's exact force, and the checks. Every linear block is a bank of N state-space
// blocks [A B; C D] (milsim.bank.LinearBank's layout: coefficients (rows, columns, N), the state and the
// inputs (columns, N)); a row's sum is formed term by term in ascending column order, a product then a sum
// (no fused multiply-add: -ffp-contract=off, and none in baseline x86-64), which is numpy's order, so every
// value is the numpy loop's. Column terms whose coefficient is zero in every run are skipped: they add an
// exact zero (only the sign of a zero sum could differ, and -0.0 == 0.0).
//
// The kernel stops after the tick whose checks flag a run (the demand beyond the divergence limit, the
// displacement beyond the smallest divergence limit, the force beyond the smallest capacity; any NaN) and
// returns that tick: the caller finds which runs stop and why (the plant's own fault messages), clears
// them, and calls again from the next tick. All arrays are the caller's (C-contiguous float64, checked
// here), so the state carries over between calls. The loop runs without the GIL.
//
// Mode 2 (reduced, the sweep's path) records no trace: each tick adds what J1-J9 need to per-run sums (Reduce),
// and J1's cross sums over lags 0..L are formed a block of ticks at a time (correlate).
//
// The reduced mode may draw the noise itself (draws): each run's two numpy Generators' bit generators (their
// capsules) and RMS values; a tick's value of run i is random_standard_normal(bitgen) * rms, the function
// Generator.standard_normal fills its output with (numpy's libnpyrandom, linked here), so each run's stream
// is the one milsim.rths.simulate.sensor_noises draws at once, value for value.

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include <numpy/random/bitgen.h>

// numpy/random/distributions.h's (libnpyrandom.a), declared here to keep numpy's C headers out
extern "C" double random_standard_normal(bitgen_t* bitgen_state);

namespace {

// One bank: coefficients c (r, m, n), state and inputs v (m, n), scratch out (r, n); per row the columns
// with a nonzero coefficient (cols (r, m), ncols (r,)).
struct Bank {
  const double* c = nullptr;
  double* v = nullptr;
  double* out = nullptr;
  const int32_t* cols = nullptr;
  const int32_t* ncols = nullptr;
  long nx = 0, nu = 0, ny = 0, r = 0, m = 0;

  double* input(long j) const { return v + (nx + j) * n_; }
  const double* output(long j) const { return out + (nx + j) * n_; }
  long n_ = 0;

  // One step of the runs lo..hi-1 (StepRuns).
  void Step(long lo, long hi) const;
};

// Four doubles (GCC's vector extension: two SSE2 operations on baseline x86-64, one AVX operation where the
// CPU has it); elementwise products and sums, each IEEE-rounded as the scalar ones.
typedef double V4 __attribute__((vector_size(32)));

inline V4 Load(const double* p) {
  V4 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline void Store(double* p, V4 v) { std::memcpy(p, &v, sizeof v); }

// Runs i..i+4Q-1 of one bank step (StepRuns), Q vector accumulators a row (the row's sum stays in registers,
// Q chains of additions overlap, and the row's loop and its exit are paid once for 4Q runs). Inlined into
// each of StepRuns's clones.
template <int Q>
__attribute__((always_inline)) inline void StepChunk(const Bank& b, long i) {
  const long n = b.n_, m = b.m;
  for (long row = 0; row < b.r; ++row) {
    double* o = b.out + row * n + i;
    const int32_t count = b.ncols[row];
    if (count == 0) {
      for (int q = 0; q < 4 * Q; ++q) o[q] = 0.0;
      continue;
    }
    const int32_t* js = b.cols + row * m;
    const double* cc = b.c + (row * m + js[0]) * n + i;
    const double* vv = b.v + js[0] * n + i;
    V4 a[Q];
    for (int q = 0; q < Q; ++q) a[q] = Load(cc + 4 * q) * Load(vv + 4 * q);
    for (int32_t t = 1; t < count; ++t) {
      cc = b.c + (row * m + js[t]) * n + i;
      vv = b.v + js[t] * n + i;
      for (int q = 0; q < Q; ++q) a[q] = a[q] + Load(cc + 4 * q) * Load(vv + 4 * q);
    }
    for (int q = 0; q < Q; ++q) Store(o + 4 * q, a[q]);
  }
}

// One step of a bank's runs lo..hi-1: every output and next-state row is the sum of its nonzero column
// terms c * v in ascending column order, a product then a sum. Thirty-two runs at a time in eight vector
// accumulators (StepChunk; each row's loop and its exit are then paid once for 32 runs), then sixteen in four,
// the rest one run at a time with the same operations. Compiled for AVX-512, AVX2 and baseline x86-64, chosen
// at load time.
__attribute__((target_clones("avx512f", "avx2", "default")))
void StepRuns(const Bank& b, long lo, long hi) {
  const long n = b.n_, m = b.m;
  long i = lo;
  for (; i + 32 <= hi; i += 32) StepChunk<8>(b, i);
  for (; i + 16 <= hi; i += 16) StepChunk<4>(b, i);
  for (; i < hi; ++i) {
    for (long row = 0; row < b.r; ++row) {
      const int32_t count = b.ncols[row];
      const int32_t* js = b.cols + row * m;
      double sum = 0.0;
      if (count > 0) {
        sum = b.c[(row * m + js[0]) * n + i] * b.v[js[0] * n + i];
        for (int32_t t = 1; t < count; ++t) {
          const double p = b.c[(row * m + js[t]) * n + i] * b.v[js[t] * n + i];
          sum = sum + p;
        }
      }
      b.out[row * n + i] = sum;
    }
  }
  for (long row = 0; row < b.nx; ++row)  // the next state
    std::memcpy(b.v + row * n + lo, b.out + row * n + lo, sizeof(double) * (hi - lo));
}

void Bank::Step(long lo, long hi) const { StepRuns(*this, lo, hi); }

// x rounded to the nearest integer, halves to even: std::nearbyint's (numpy's rint's) value, without its
// call: below 2^52 in magnitude, adding and subtracting 2^52 (signed as x) rounds in the default rounding mode
// (to nearest, ties to even), and the sign is x's (rint(-0.3) is -0.0); larger magnitudes, infinities and NaN
// are x itself. The compiler may not fold (x + t) - t without -ffast-math. Branch-free, so that the
// converter's loop vectorises.
inline double RoundHalfEven(double x) {
  constexpr double kTwo52 = 4503599627370496.0;
  const double t = std::copysign(kTwo52, x);
  const double r = std::copysign((x + t) - t, x);
  return std::fabs(x) < kTwo52 ? r : x;
}

// A converter: clip to +-limit, then quantum * round-half-even(x / quantum); NaN passes (its comparisons are
// false).
struct Convert {
  bool on = false;
  double limit = 0.0, quantum = 0.0;

  void Apply(double* __restrict x, long lo, long hi) const {
    if (!on) return;
    const double low = -limit, high = limit, q = quantum;
    int exponent;
    if (q > 0.0 && std::frexp(q, &exponent) == 0.5) {  // a power of two: y / q is exactly y * (1 / q)
      const double inverse = 1.0 / q;
      for (long i = lo; i < hi; ++i) {
        double y = x[i];
        y = y < low ? low : y;
        y = y > high ? high : y;
        x[i] = RoundHalfEven(y * inverse) * q;
      }
    } else if (q != 0.0) {
      for (long i = lo; i < hi; ++i) {
        double y = x[i];
        y = y < low ? low : y;
        y = y > high ? high : y;
        x[i] = RoundHalfEven(y / q) * q;
      }
    } else {
      for (long i = lo; i < hi; ++i) {
        double y = x[i];
        y = y < low ? low : y;
        x[i] = y > high ? high : y;
      }
    }
  }
};

// Buffers of the call's arrays, released at the end of the call.
class Buffers {
 public:
  ~Buffers() {
    for (Py_buffer& b : held_) PyBuffer_Release(&b);
  }
  // A writable C-contiguous float64 (or int32) array of exactly `count` elements, or nullptr with an error.
  template <typename T>
  T* Get(PyObject* object, Py_ssize_t count, const char* name, const char* format, bool at_least = false) {
    Py_buffer view;
    if (PyObject_GetBuffer(object, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) != 0) {
      PyErr_Format(PyExc_TypeError, "%s must be a writable C-contiguous array", name);
      return nullptr;
    }
    held_.push_back(view);
    if (view.itemsize != static_cast<Py_ssize_t>(sizeof(T)) || view.format == nullptr ||
        std::strcmp(view.format, format) != 0 ||
        (at_least ? view.len < count * static_cast<Py_ssize_t>(sizeof(T))
                  : view.len != count * static_cast<Py_ssize_t>(sizeof(T)))) {
      PyErr_Format(PyExc_ValueError, "%s must hold %s%zd elements of format %s", name, at_least ? "at least " : "",
                   count, format);
      return nullptr;
    }
    return static_cast<T*>(view.buf);
  }

 private:
  std::vector<Py_buffer> held_;
};

bool ParseBank(PyObject* tuple, long n, Buffers& buffers, Bank* bank, const char* name) {
  PyObject *c, *v, *out, *cols, *ncols;
  long nx, nu, ny;
  if (!PyArg_ParseTuple(tuple, "OOOOOlll", &c, &v, &out, &cols, &ncols, &nx, &nu, &ny)) return false;
  if (nx < 0 || nu < 1 || ny < 1) {
    PyErr_Format(PyExc_ValueError, "bank %s: nx >= 0, nu >= 1 and ny >= 1, got %ld, %ld, %ld", name, nx, nu, ny);
    return false;
  }
  bank->nx = nx;
  bank->nu = nu;
  bank->ny = ny;
  bank->r = nx + ny;
  bank->m = nx + nu;
  bank->n_ = n;
  bank->c = buffers.Get<double>(c, bank->r * bank->m * n, name, "d");
  if (!bank->c) return false;
  bank->v = buffers.Get<double>(v, bank->m * n, name, "d");
  if (!bank->v) return false;
  bank->out = buffers.Get<double>(out, bank->r * n, name, "d");
  if (!bank->out) return false;
  bank->cols = buffers.Get<int32_t>(cols, bank->r * bank->m, name, "i");
  if (!bank->cols) return false;
  bank->ncols = buffers.Get<int32_t>(ncols, bank->r, name, "i");
  if (!bank->ncols) return false;
  for (long row = 0; row < bank->r; ++row) {
    if (bank->ncols[row] < 0 || bank->ncols[row] > bank->m) {
      PyErr_Format(PyExc_ValueError, "bank %s: row %ld lists %d columns, at most %ld", name, row,
                   static_cast<int>(bank->ncols[row]), bank->m);
      return false;
    }
    for (int32_t t = 0; t < bank->ncols[row]; ++t) {
      const int32_t j = bank->cols[row * bank->m + t];
      if (j < 0 || j >= bank->m) {
        PyErr_Format(PyExc_ValueError, "bank %s: column %d outside [0, %ld)", name, static_cast<int>(j), bank->m);
        return false;
      }
    }
  }
  return true;
}

bool ParseConvert(PyObject* tuple, Convert* conv) {
  int on;
  if (!PyArg_ParseTuple(tuple, "pdd", &on, &conv->limit, &conv->quantum)) return false;
  conv->on = on != 0;
  return true;
}

// What a call keeps of its ticks (settings' mode).
enum Mode { kTraces = 0, kTracesAll = 1, kReduce = 2 };

// The per-run sums the reduced mode keeps (kReduce; rows of `sums`, then of `peaks`), x_t1 the target's floor 1,
// x_m the measured displacement, y the monolithic reference, e2 = x_m - x_t1, e4 = x_m - y1, e6 = x_t2 - y2,
// e7 = x_t3 - y3 (milsim.metrics.rths_criteria's errors): sums of x_t1, x_t1^2, x_m, x_m^2, e2, e2^2, e4, e4^2,
// e6, e6^2, e7, e7^2; peaks max |x_t1|, |e2|, |e4|, |e6|, |e7|. Beside them, for J1's correlation at the lags
// l = 0..L: cross[l] = sum of x_m[k] x_t1[k - l] (Correlate, a block of ticks at a time), the first L values of
// x_m (head) and the last L + 1 of x_t1 (ring, at k mod (L + 1)).
constexpr long kSums = 12, kPeaks = 5;

// The ticks of one call (Run's loop), compiled for AVX-512, AVX2 and baseline x86-64, chosen at load time.
struct Loop {
  long k0, k_end, ticks, n, lo, hi, lag, extras;
  int derivative, mode;
  double tick, demand_limit, x_limit, capacity;
  const Bank *numerical, *prefilter, *pi, *plant;
  const Convert *conv_f, *conv_z1, *conv_z1d, *conv_z1c, *inner_da, *inner_ad;
  const double *z0, *noise_x, *noise_f, *ke, *ce, *me;
  long noise_stride;  // noise of run i at tick k: [k * noise_stride + i] (n: (ticks, n) arrays; 0: one row)
  // or (draw) drawn a tick at a time: run i's bit generators and RMS values (the module comment)
  bool draw;
  bitgen_t* const* gen_x;
  bitgen_t* const* gen_f;
  const double *sd_x, *sd_f;
  double *rec, *x, *f, *f_act, *dx, *observed, *peak, *ring, *w, *x_old;
  // kReduce: the planes of the tick (8, n), the reference (ticks, 3), the sums (module comment above)
  double* tick_planes;
  const double* reference;
  double *sums, *peaks, *cross, *head, *xt_ring;
  long max_lag, xt1_extra;  // x_t1: the numerical substructure's extra output xt1_extra, or z1d when < 0
  // the block of ticks block_start.. (at most block_width) whose x_m and x_t1 Correlate sums: m_block (width, n),
  // r_block (L + width, n), its first L rows x_t1 of the L ticks before the block (zero before tick 0)
  double *m_block, *r_block;
  long block_start, block_width;
};

// Division by tick: a multiplication by 1 / tick where that is exact (a power of two, e.g. 1/4096 s), which
// gives the quotient's bits; a division otherwise.
inline bool PowerOfTwo(double value) {
  int exponent;
  return value > 0.0 && std::frexp(value, &exponent) == 0.5;
}

// One tick's reduction (kReduce) of the runs lo..hi-1: the sums, peaks and J1's cross sums (Loop's comment).
// Each sum adds one term a tick, in tick order, whatever the tile or the vector width.
inline void Reduce(const Loop& a, long k, const double* __restrict xt1, const double* __restrict xt2,
                   const double* __restrict xt3, const double* __restrict xm) {
  const long n = a.n, lo = a.lo, hi = a.hi, lags = a.max_lag;
  const double y1 = a.reference[3 * k], y2 = a.reference[3 * k + 1], y3 = a.reference[3 * k + 2];
  // one pointer a row (restrict: no row overlaps another or the inputs), so that the loop vectorises
  double* __restrict s0 = a.sums;
  double* __restrict s1 = s0 + n;
  double* __restrict s2 = s0 + 2 * n;
  double* __restrict s3 = s0 + 3 * n;
  double* __restrict s4 = s0 + 4 * n;
  double* __restrict s5 = s0 + 5 * n;
  double* __restrict s6 = s0 + 6 * n;
  double* __restrict s7 = s0 + 7 * n;
  double* __restrict s8 = s0 + 8 * n;
  double* __restrict s9 = s0 + 9 * n;
  double* __restrict s10 = s0 + 10 * n;
  double* __restrict s11 = s0 + 11 * n;
  double* __restrict p0 = a.peaks;
  double* __restrict p1 = p0 + n;
  double* __restrict p2 = p0 + 2 * n;
  double* __restrict p3 = p0 + 3 * n;
  double* __restrict p4 = p0 + 4 * n;
  // no row overlaps another (GCC does not act on restrict-qualified locals: without ivdep it checks 20
  // pointers for overlap at run time, gives up, and leaves this loop scalar)
#pragma GCC ivdep
  for (long i = lo; i < hi; ++i) {
    const double m = xm[i], r = xt1[i];
    const double e2 = m - r, e4 = m - y1, e6 = xt2[i] - y2, e7 = xt3[i] - y3;
    s0[i] += r;
    s1[i] += r * r;
    s2[i] += m;
    s3[i] += m * m;
    s4[i] += e2;
    s5[i] += e2 * e2;
    s6[i] += e4;
    s7[i] += e4 * e4;
    s8[i] += e6;
    s9[i] += e6 * e6;
    s10[i] += e7;
    s11[i] += e7 * e7;
    const double v0 = std::fabs(r), v1 = std::fabs(e2), v2 = std::fabs(e4), v3 = std::fabs(e6), v4 = std::fabs(e7);
    p0[i] = v0 > p0[i] ? v0 : p0[i];
    p1[i] = v1 > p1[i] ? v1 : p1[i];
    p2[i] = v2 > p2[i] ? v2 : p2[i];
    p3[i] = v3 > p3[i] ? v3 : p3[i];
    p4[i] = v4 > p4[i] ? v4 : p4[i];
  }
  const long slots = lags + 1;
  std::memcpy(a.xt_ring + (k % slots) * n + lo, xt1 + lo, sizeof(double) * (hi - lo));
  if (k < lags) std::memcpy(a.head + k * n + lo, xm + lo, sizeof(double) * (hi - lo));
  // J1's cross sums a block of ticks later (Correlate): x_m and x_t1 of the tick, a row each
  const long col = k - a.block_start;
  std::memcpy(a.m_block + col * n + lo, xm + lo, sizeof(double) * (hi - lo));
  std::memcpy(a.r_block + (lags + col) * n + lo, xt1 + lo, sizeof(double) * (hi - lo));
}

__attribute__((target_clones("avx512f", "avx2", "default")))
long RunTicks(const Loop& a, long* ring_pos, bool* flagged_out) {
  const long ticks = a.ticks, n = a.n, lo = a.lo, hi = a.hi, lag = a.lag, extras = a.extras;
  const int derivative = a.derivative, mode = a.mode;
  const double tick = a.tick, demand_limit = a.demand_limit, x_limit = a.x_limit, capacity = a.capacity;
  const Bank &numerical = *a.numerical, &prefilter = *a.prefilter, &pi = *a.pi, &plant = *a.plant;
  const Convert &conv_f = *a.conv_f, &conv_z1 = *a.conv_z1, &conv_z1d = *a.conv_z1d, &conv_z1c = *a.conv_z1c,
                &inner_da = *a.inner_da, &inner_ad = *a.inner_ad;
  const double *z0 = a.z0, *noise_x = a.noise_x, *noise_f = a.noise_f, *ke = a.ke, *ce = a.ce, *me = a.me;
  double *rec = a.rec, *x = a.x, *f = a.f, *f_act = a.f_act, *dx = a.dx, *observed = a.observed, *peak = a.peak;
  double *ring = a.ring, *w = a.w, *x_old = a.x_old;
  const bool exact_rate = PowerOfTwo(tick);
  const bool reduce = mode == kReduce;
  const double rate = 1.0 / tick;
  long pos = *ring_pos;
  // a trace plane's row at tick k, or (kReduce) the tick's own row, overwritten each tick
  auto plane = [&](long p, long k) { return reduce ? a.tick_planes + p * n : rec + (p * ticks + k) * n; };
  // out = base + the noise of tick k: drawn here (draws), or read from the caller's noise array
  auto add_noise = [&](double* out, const double* base, const double* noise, bitgen_t* const* gens,
                       const double* sd, long k) {
    if (a.draw) {
      for (long i = lo; i < hi; ++i) out[i] = base[i] + random_standard_normal(gens[i]) * sd[i];
      return;
    }
    const double* row = noise + k * a.noise_stride;
    for (long i = lo; i < hi; ++i) out[i] = base[i] + row[i];
  };
  long k = a.k0;
  bool flagged = false;
  for (; k < a.k_end; ++k) {
    // 1 sense (the plant's state at t_k), 2 w and z1m
    if (mode == kTracesAll) {  // f and z1 at the tick (the results read neither: the caller may leave them out)
      std::memcpy(plane(0, k) + lo, f + lo, sizeof(double) * (hi - lo));
      std::memcpy(plane(1, k) + lo, x + lo, sizeof(double) * (hi - lo));
    }
    if (!reduce) std::memcpy(plane(7, k) + lo, observed + lo, sizeof(double) * (hi - lo));
    add_noise(w, f, noise_f, a.gen_f, a.sd_f, k);
    conv_f.Apply(w, lo, hi);
    if (lag > 0) {
      double* slot = ring + pos * n;
      for (long i = lo; i < hi; ++i) {
        const double older = slot[i];
        slot[i] = w[i];
        w[i] = older;
      }
      pos = (pos + 1) % lag;
    }
    if (!reduce) std::memcpy(plane(4, k) + lo, w + lo, sizeof(double) * (hi - lo));
    double* z1m = plane(5, k);
    add_noise(z1m, x, noise_x, a.gen_x, a.sd_x, k);
    conv_z1.Apply(z1m, lo, hi);
    // 3 the numerical substructure, its A/D
    {
      double* in0 = numerical.input(0);
      double* in1 = numerical.input(1);
      const double z0k = z0[k];
      for (long i = lo; i < hi; ++i) in0[i] = z0k;
      std::memcpy(in1 + lo, w + lo, sizeof(double) * (hi - lo));
    }
    numerical.Step(lo, hi);
    double* z1d = plane(2, k);
    std::memcpy(z1d + lo, numerical.output(0) + lo, sizeof(double) * (hi - lo));
    if (!reduce) {
      for (long j = 0; j < extras; ++j)
        std::memcpy(plane(8 + j, k) + lo, numerical.output(1 + j) + lo, sizeof(double) * (hi - lo));
    }
    conv_z1d.Apply(z1d, lo, hi);
    if (reduce) {
      const double* xt1 = a.xt1_extra < 0 ? z1d : numerical.output(1 + a.xt1_extra);
      Reduce(a, k, xt1, numerical.output(1 + extras - 2), numerical.output(1 + extras - 1), z1m);
    }
    // 4 the tracking controller: r = DA(prefilter(x_t)), u = PI(AD(r - x_m))
    std::memcpy(prefilter.input(0) + lo, z1d + lo, sizeof(double) * (hi - lo));
    prefilter.Step(lo, hi);
    double* r = plane(6, k);
    std::memcpy(r + lo, prefilter.output(0) + lo, sizeof(double) * (hi - lo));
    inner_da.Apply(r, lo, hi);
    double* e = pi.input(0);
    for (long i = lo; i < hi; ++i) e[i] = r[i] - z1m[i];
    inner_ad.Apply(e, lo, hi);
    pi.Step(lo, hi);
    double* z1c = plane(3, k);
    std::memcpy(z1c + lo, pi.output(0) + lo, sizeof(double) * (hi - lo));
    conv_z1c.Apply(z1c, lo, hi);
    // 5 actuate, 6 advance: (x, F_act) at t_k+1, the load cell's force
    if (derivative) std::memcpy(x_old + lo, x + lo, sizeof(double) * (hi - lo));
    std::memcpy(plant.input(0) + lo, z1c + lo, sizeof(double) * (hi - lo));
    plant.Step(lo, hi);
    std::memcpy(x + lo, plant.output(0) + lo, sizeof(double) * (hi - lo));
    std::memcpy(f_act + lo, plant.output(1) + lo, sizeof(double) * (hi - lo));
    std::memcpy(observed + lo, f_act + lo, sizeof(double) * (hi - lo));
    for (long i = lo; i < hi; ++i) {  // a NaN leaves it (the comparison is false); fmax's value, inline
      const double v = std::fabs(f_act[i]);
      peak[i] = v > peak[i] ? v : peak[i];
    }
    if (derivative) {
      for (long i = lo; i < hi; ++i) {
        const double new_dx = exact_rate ? (x[i] - x_old[i]) * rate : (x[i] - x_old[i]) / tick;
        const double ddx = exact_rate ? (new_dx - dx[i]) * rate : (new_dx - dx[i]) / tick;
        dx[i] = new_dx;
        double force = ke[i] * x[i];
        force = force + ce[i] * new_dx;
        force = force + me[i] * ddx;
        f[i] = force;
      }
    } else {
      std::memcpy(f + lo, f_act + lo, sizeof(double) * (hi - lo));
    }
    // the checks: the demand's divergence, the displacement, the capacity (NaN fails each)
    int bad = 0;
    for (long i = lo; i < hi; ++i) {
      bad |= static_cast<int>(!(std::fabs(z1c[i]) < demand_limit)) | static_cast<int>(!(std::fabs(x[i]) < x_limit)) |
             static_cast<int>(!(std::fabs(f_act[i]) <= capacity));
    }
    if (bad) {
      flagged = true;
      break;
    }
  }
  *ring_pos = pos;
  *flagged_out = flagged;
  return k;
}

// run(k0, ticks, n, lo, hi, banks, arrays, converters, settings) -> (k, ring_pos): the runs lo..hi-1 only
// (runs are independent; a tile of runs keeps its blocks' coefficients in the first-level cache), from tick k0
// to k_end
//   banks: (numerical, prefilter, pi, plant), each (c, v, out, cols, ncols, nx, nu, ny)
//   arrays: (z0 (ticks,), noise_x, noise_f (run i at tick k: [k * noise_stride + i]),
//            rec (8 + extras, ticks, n; any size under kReduce), x, f, f_act, dx, observed, peak, ke, ce, me
//            (n each), ring (max(lag, 1), n), scratch (2, n),
//            then under kReduce only (any size otherwise): tick planes (8, n), reference (ticks, 3), sums (12, n),
//            peaks (5, n), cross (L + 1, n; Correlate's), head (max(L, 1), n), xt ring (L + 1, n), m_block (width, n),
//            r_block (L + width, n))
//   converters: (f, z1, z1d, z1c, inner_da, inner_ad), each (on, limit, quantum)
//   settings: (tick, lag_f, ring_pos, derivative, demand_limit, x_limit, capacity, extras, mode, k_end,
//              noise_stride, L, xt1_extra, block_start, block_width)
//   draws (optional, kReduce only): None, or (bit generators of x (n capsules), of f (n), RMS of x (n,), of f (n,)):
//            the noise drawn here (the module comment); noise_x and noise_f are then not read (any size)
PyObject* Run(PyObject* self, PyObject* args) {
  (void)self;
  long k0, ticks, n, lo, hi;
  PyObject *banks, *arrays, *converters, *settings, *draws = Py_None;
  if (!PyArg_ParseTuple(args, "lllllO!O!O!O!|O", &k0, &ticks, &n, &lo, &hi, &PyTuple_Type, &banks, &PyTuple_Type,
                        &arrays, &PyTuple_Type, &converters, &PyTuple_Type, &settings, &draws))
    return nullptr;
  double tick, demand_limit, x_limit, capacity;
  long lag, pos, extras, k_end, noise_stride, max_lag, xt1_extra, block_start,
      block_width;
  int derivative, mode;
  if (!PyArg_ParseTuple(settings, "dllpdddlillllll", &tick, &lag, &pos, &derivative, &demand_limit, &x_limit,
                        &capacity, &extras, &mode, &k_end, &noise_stride, &max_lag,
                        &xt1_extra, &block_start, &block_width))
    return nullptr;
  if (n < 1 || ticks < 0 || k0 < 0 || k0 > k_end || k_end > ticks || lo < 0 || hi > n || lo >= hi) {
    PyErr_Format(PyExc_ValueError, "run: n >= 1, 0 <= k0 <= k_end <= ticks and 0 <= lo < hi <= n, got n %ld, "
                 "k0 %ld, k_end %ld, ticks %ld, lo %ld, hi %ld", n, k0, k_end, ticks, lo, hi);
    return nullptr;
  }
  if (lag < 0 || extras < 0 || (lag > 0 && (pos < 0 || pos >= lag))) {
    PyErr_Format(PyExc_ValueError, "run: lag >= 0, extras >= 0 and ring position in [0, lag), got %ld, %ld, %ld",
                 lag, extras, pos);
    return nullptr;
  }
  if (mode < kTraces || mode > kReduce) {
    PyErr_Format(PyExc_ValueError, "run: mode must be 0 (traces), 1 (all traces) or 2 (reduce), got %d", mode);
    return nullptr;
  }
  if (noise_stride < 0) {
    PyErr_Format(PyExc_ValueError, "run: noise_stride >= 0, got %ld", noise_stride);
    return nullptr;
  }
  if (mode == kReduce && (extras < 2 || max_lag < 0 || xt1_extra >= extras || max_lag >= ticks || block_start < 0 ||
                          block_start > k0 || k_end - block_start > block_width)) {
    PyErr_Format(PyExc_ValueError, "run: the reduced mode needs two extras or more (x_t2, x_t3), 0 <= L < ticks and "
                 "x_t1's extra below extras, and its block of ticks from block_start (<= k0) holding k_end, got extras %ld, "
                 "L %ld, x_t1 %ld, block %ld + %ld", extras, max_lag, xt1_extra, block_start, block_width);
    return nullptr;
  }
  Buffers buffers;
  Bank bank[4];
  const char* names[4] = {"numerical", "prefilter", "pi", "plant"};
  if (PyTuple_GET_SIZE(banks) != 4) {
    PyErr_SetString(PyExc_ValueError, "run: four banks (numerical, prefilter, pi, plant)");
    return nullptr;
  }
  for (int b = 0; b < 4; ++b)
    if (!ParseBank(PyTuple_GET_ITEM(banks, b), n, buffers, &bank[b], names[b])) return nullptr;
  const Bank &numerical = bank[0], &prefilter = bank[1], &pi = bank[2], &plant = bank[3];
  if (numerical.nu != 2 || numerical.ny != 1 + extras || prefilter.nu != 1 || prefilter.ny != 1 || pi.nu != 1 ||
      pi.ny != 1 || plant.nu != 1 || plant.ny != 2) {
    PyErr_SetString(PyExc_ValueError, "run: banks of the vRTHS loop: numerical (z0, w) -> (z1d, extras), "
                                      "prefilter and pi 1 -> 1, plant z1c -> (x, F_act)");
    return nullptr;
  }
  Convert conv[6];
  if (PyTuple_GET_SIZE(converters) != 6) {
    PyErr_SetString(PyExc_ValueError, "run: six converters (f, z1, z1d, z1c, inner D/A, inner A/D)");
    return nullptr;
  }
  for (int c = 0; c < 6; ++c)
    if (!ParseConvert(PyTuple_GET_ITEM(converters, c), &conv[c])) return nullptr;
  const Convert &conv_f = conv[0], &conv_z1 = conv[1], &conv_z1d = conv[2], &conv_z1c = conv[3],
                &inner_da = conv[4], &inner_ad = conv[5];
  if (PyTuple_GET_SIZE(arrays) != 24) {
    PyErr_SetString(PyExc_ValueError, "run: twenty-four arrays");
    return nullptr;
  }
  const bool reduce = mode == kReduce;
  const long nrec = 8 + extras;
  auto item = [&](int i) { return PyTuple_GET_ITEM(arrays, i); };
  const bool draw = draws != Py_None;
  std::vector<bitgen_t*> gens(draw ? 2 * n : 0);
  const double *sd_x = nullptr, *sd_f = nullptr;
  if (draw) {
    PyObject *gx, *gf, *sx, *sf;
    if (!reduce) {
      PyErr_SetString(PyExc_ValueError, "run: the noise is drawn in the reduced mode (2) only");
      return nullptr;
    }
    if (!PyArg_ParseTuple(draws, "O!O!OO", &PyTuple_Type, &gx, &PyTuple_Type, &gf, &sx, &sf)) return nullptr;
    sd_x = buffers.Get<double>(sx, n, "RMS of x", "d");
    sd_f = sd_x ? buffers.Get<double>(sf, n, "RMS of f", "d") : nullptr;
    if (!sd_f) return nullptr;
    if (PyTuple_GET_SIZE(gx) != n || PyTuple_GET_SIZE(gf) != n) {
      PyErr_Format(PyExc_ValueError, "run: draws need %ld bit generators of x and of f, got %zd and %zd", n,
                   PyTuple_GET_SIZE(gx), PyTuple_GET_SIZE(gf));
      return nullptr;
    }
    for (long i = 0; i < 2 * n; ++i) {
      PyObject* capsule = PyTuple_GET_ITEM(i < n ? gx : gf, i < n ? i : i - n);
      gens[i] = static_cast<bitgen_t*>(PyCapsule_GetPointer(capsule, "BitGenerator"));
      if (!gens[i]) return nullptr;  // not a numpy bit generator's capsule: PyCapsule_GetPointer's error
    }
  }
  // the noise read: the last tick of the call of the last run (none when drawn here)
  const Py_ssize_t noise_count =
      (k_end > k0 && !draw) ? (k_end - 1) * noise_stride + n : 0;
  double* z0 = buffers.Get<double>(item(0), ticks, "z0", "d");
  double* noise_x = z0 ? buffers.Get<double>(item(1), noise_count, "noise_x", "d", true) : nullptr;
  double* noise_f = noise_x ? buffers.Get<double>(item(2), noise_count, "noise_f", "d", true) : nullptr;
  double* rec = noise_f ? buffers.Get<double>(item(3), reduce ? 0 : nrec * ticks * n, "rec", "d", reduce) : nullptr;
  double* vec[9] = {nullptr};
  const char* vec_names[9] = {"x", "f", "f_act", "dx", "observed", "peak", "ke", "ce", "me"};
  bool ok = rec != nullptr;
  for (int i = 0; ok && i < 9; ++i) ok = (vec[i] = buffers.Get<double>(item(4 + i), n, vec_names[i], "d")) != nullptr;
  double* ring = ok ? buffers.Get<double>(item(13), (lag > 0 ? lag : 1) * n, "ring", "d") : nullptr;
  double* scratch = ring ? buffers.Get<double>(item(14), 2 * n, "scratch", "d") : nullptr;
  if (!scratch) return nullptr;
  double* reduced[9] = {nullptr};
  if (reduce) {
    const Py_ssize_t counts[9] = {8 * n, 3 * ticks, kSums * n, kPeaks * n, (max_lag + 1) * n,
                                  (max_lag > 0 ? max_lag : 1) * n, (max_lag + 1) * n, n * block_width,
                                  n * (block_width + max_lag)};
    const char* reduced_names[9] = {"tick planes", "reference", "sums", "peaks", "cross", "head", "xt ring",
                                    "m_block", "r_block"};
    for (int i = 0; i < 9; ++i)
      if (!(reduced[i] = buffers.Get<double>(item(15 + i), counts[i], reduced_names[i], "d"))) return nullptr;
  }
  double *x = vec[0], *f = vec[1], *f_act = vec[2], *dx = vec[3], *observed = vec[4], *peak = vec[5];
  const double *ke = vec[6], *ce = vec[7], *me = vec[8];
  double* w = scratch;
  double* x_old = scratch + n;
  // the record's planes: f, z1, z1d, z1c, w, z1m, r, F, then the numerical substructure's extra outputs

  Loop loop{k0, k_end, ticks, n, lo, hi, lag, extras, derivative, mode, tick, demand_limit, x_limit, capacity,
            &numerical, &prefilter, &pi, &plant, &conv_f, &conv_z1, &conv_z1d, &conv_z1c, &inner_da, &inner_ad,
            z0, noise_x, noise_f, ke, ce, me, noise_stride, draw,
            gens.data(), gens.data() + (draw ? n : 0), sd_x, sd_f,
            rec, x, f, f_act, dx, observed, peak, ring, w, x_old,
            reduced[0], reduced[1], reduced[2], reduced[3], reduced[4], reduced[5], reduced[6], max_lag, xt1_extra,
            reduced[7], reduced[8], block_start, block_width};
  bool flagged = false;
  long k = k0;
  Py_BEGIN_ALLOW_THREADS
  k = RunTicks(loop, &pos, &flagged);
  Py_END_ALLOW_THREADS
  (void)flagged;
  return Py_BuildValue("(ll)", k, lag > 0 ? pos : 0L);
}

// J1's cross sums over a block of `count` ticks of the runs lo..hi-1: cross[l][i] += sum over the block's ticks k
// of x_m[k] x_t1[k - l], l = 0..L (m_block (width, n), r_block (L + width, n), Loop's comment). Eight runs at a
// time are copied into rows of their own (one cache line of each tick's row read at once), then each run's sums
// four lags at a time in four-tick vectors, the partial sums added in a fixed order (the sums do not depend on
// the tiles or threads). Then the block's last L rows of x_t1 move to the front, the history of the next block.
__attribute__((target_clones("avx512f", "avx2", "default")))
void CorrelateRuns(const double* m_block, double* r_block, double* cross, long n, long lo, long hi, long width,
                   long count, long lags) {
  constexpr long kGroup = 8;
  const long stride = width + lags;
  const long vec_end = count - count % 4;
  std::vector<double> own_m(kGroup * width), own_r(kGroup * stride);
  for (long i0 = lo; i0 < hi; i0 += kGroup) {
    const long g = hi - i0 < kGroup ? hi - i0 : kGroup;
    for (long k = 0; k < count; ++k)
      for (long q = 0; q < g; ++q) own_m[q * width + k] = m_block[k * n + i0 + q];
    for (long k = 0; k < lags + count; ++k)
      for (long q = 0; q < g; ++q) own_r[q * stride + k] = r_block[k * n + i0 + q];
    for (long q = 0; q < g; ++q) {
      const double* m = own_m.data() + q * width;
      const double* r = own_r.data() + q * stride + lags;  // r[k - l] for k - l >= -L
      for (long l0 = 0; l0 <= lags; l0 += 4) {
        const long nl = lags + 1 - l0 < 4 ? lags + 1 - l0 : 4;
        V4 acc[4] = {V4{0, 0, 0, 0}, V4{0, 0, 0, 0}, V4{0, 0, 0, 0}, V4{0, 0, 0, 0}};
        for (long k = 0; k < vec_end; k += 4) {
          const V4 mk = Load(m + k);
          for (long j = 0; j < 4; ++j)
            if (j < nl) acc[j] = acc[j] + mk * Load(r + k - (l0 + j));
        }
        for (long j = 0; j < nl; ++j) {
          double sum = (acc[j][0] + acc[j][1]) + (acc[j][2] + acc[j][3]);
          for (long k = vec_end; k < count; ++k) sum = sum + m[k] * r[k - (l0 + j)];
          cross[(l0 + j) * n + i0 + q] += sum;
        }
      }
    }
  }
  for (long j = 0; j < lags; ++j)
    std::memmove(r_block + j * n + lo, r_block + (count + j) * n + lo, sizeof(double) * (hi - lo));
}

// correlate(m_block, r_block, cross, n, lo, hi, width, count, L): CorrelateRuns on C-contiguous float64 arrays.
PyObject* Correlate(PyObject* self, PyObject* args) {
  (void)self;
  PyObject *m_obj, *r_obj, *c_obj;
  long n, lo, hi, width, count, lags;
  if (!PyArg_ParseTuple(args, "OOOllllll", &m_obj, &r_obj, &c_obj, &n, &lo, &hi, &width, &count, &lags))
    return nullptr;
  if (n < 1 || lo < 0 || hi > n || lo >= hi || width < 1 || count < 0 || count > width || lags < 0) {
    PyErr_Format(PyExc_ValueError, "correlate: 0 <= lo < hi <= n, 0 <= count <= width and L >= 0, got n %ld, lo %ld, "
                 "hi %ld, width %ld, count %ld, L %ld", n, lo, hi, width, count, lags);
    return nullptr;
  }
  Buffers buffers;
  double* m = buffers.Get<double>(m_obj, width * n, "m_block", "d");
  double* r = m ? buffers.Get<double>(r_obj, (width + lags) * n, "r_block", "d") : nullptr;
  double* c = r ? buffers.Get<double>(c_obj, (lags + 1) * n, "cross", "d") : nullptr;
  if (!c) return nullptr;
  Py_BEGIN_ALLOW_THREADS
  CorrelateRuns(m, r, c, n, lo, hi, width, count, lags);
  Py_END_ALLOW_THREADS
  Py_RETURN_NONE;
}

PyMethodDef kMethods[] = {
    {"run", Run, METH_VARARGS,
     "run(k0, ticks, n, lo, hi, banks, arrays, converters, settings[, draws]) -> (k, ring_pos): the vectorised "
     "vRTHS loop "
     "of runs lo..hi-1 from tick k0 until k_end (k = k_end) or the first tick whose checks flag a run (k, that "
     "tick, done); its traces recorded, or (mode 2) reduced to what J1-J9 need, its noise drawn here when "
     "draws are given."},
    {"correlate", Correlate, METH_VARARGS,
     "correlate(m_block, r_block, cross, n, lo, hi, width, count, L): J1's cross sums of a block of ticks of the "
     "reduced mode (mode 2) for runs lo..hi-1."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_rths", "The vectorised vRTHS loop over its ticks (rths_kernel.cc).",
                       -1, kMethods, nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__rths(void) { return PyModule_Create(&kModule); }
