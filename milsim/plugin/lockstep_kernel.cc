// milsim.plugin._lockstep: the elementwise per-tick work of milsim/batch_loop.py's run_lockstep over all rigs,
// in two calls a tick (before and after Batch.step) instead of about 45 numpy ufunc calls.
//
// make(spec) takes the loop's own numpy arrays (a dict; the trace rows, the sensors' strided columns, the
// banks' coefficients and buffers, the rings, the monitors' state) and returns a capsule holding their
// buffers; pre(kernel, k) and post(kernel, k) then read and write those same arrays, so the Python loop's
// per-rig checks (_stop_rigs, the monitors' candidates()/check()/stop()) see the state they would see after
// the numpy path. Every floating-point operation is the numpy loop's, in its order: a product then a sum
// (no fused multiply-add: -ffp-contract=off, no fast-math), a bank's row summed over the bank's columns in
// ascending order (milsim.bank.LinearBank: the same column list for every row, zero coefficients included,
// so that 0 * NaN and the sign of zero are numpy's), Horner's rule as the loop writes it, the interlock's
// rows left to right with the input term last. So each rig's traces are the numpy path's bit for bit.
//
// Differences in form, not in value: a bank's next state is written back into the buffer it was read from
// (LinearBank keeps _current == 0; its other buffer is scratch), the interlock's lags are copied back into
// the same y, the tracking monitors' c1/c2 are updated in place and their count's settle is done at the next
// pre (before anything reads it). The reductions are the Python expressions' elementwise: all(z < L and
// z > -L) is (max < L and min > -L), NaN included. The one superset: "a NaN in act" (numpy's sum of act is
// NaN) is tested as any |act| not <= 1e300, which holds whenever that sum can be NaN (a flagged tick only
// runs the per-rig checks, which find the same rigs).

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace {

// A numpy array's buffer (any strides), kept for the kernel's life.
struct Arr {
  char* p = nullptr;
  int ndim = 0;
  Py_ssize_t shape[3] = {1, 1, 1};
  Py_ssize_t strides[3] = {0, 0, 0};
  char type = 0;  // 'd' float64, 'q' int64, 'i' int32, '?' bool

  double& d1(Py_ssize_t i) const { return *reinterpret_cast<double*>(p + i * strides[0]); }
  double& d2(Py_ssize_t a, Py_ssize_t i) const {
    return *reinterpret_cast<double*>(p + a * strides[0] + i * strides[1]);
  }
  double& d3(Py_ssize_t a, Py_ssize_t b, Py_ssize_t i) const {
    return *reinterpret_cast<double*>(p + a * strides[0] + b * strides[1] + i * strides[2]);
  }
  int64_t& q1(Py_ssize_t i) const { return *reinterpret_cast<int64_t*>(p + i * strides[0]); }
  bool b1(Py_ssize_t i) const { return *reinterpret_cast<const bool*>(p + i * strides[0]); }
  void set_b1(Py_ssize_t i, bool v) const { *reinterpret_cast<bool*>(p + i * strides[0]) = v; }
  bool nonzero2(Py_ssize_t a, Py_ssize_t i) const {
    const char* q = p + a * strides[0] + i * strides[1];
    if (type == 'i') return *reinterpret_cast<const int32_t*>(q) != 0;
    return *reinterpret_cast<const int64_t*>(q) != 0;
  }
};

char TypeOf(const Py_buffer& v) {
  if (v.format == nullptr) return 'B';
  const char* f = v.format;
  while (*f == '<' || *f == '=' || *f == '@' || *f == '>' || *f == '!') ++f;
  const char c = *f;
  if (c == 'd' && v.itemsize == 8) return 'd';
  if ((c == 'l' || c == 'q') && v.itemsize == 8) return 'q';
  if ((c == 'i' || c == 'l') && v.itemsize == 4) return 'i';
  if (c == '?' && v.itemsize == 1) return '?';
  return 'B';
}

struct Ring {
  bool on = false;
  Arr rows;    // (length, n)
  Arr delays;  // (n,) int64
  Py_ssize_t length = 0;

  // rows[k % length] = value; out = rows[(k - delay) % length] (Python's modulo), rig by rig.
  void Push(long k, Py_ssize_t i, double value, double* out) const {
    rows.d2(k % length, i) = value;
    Py_ssize_t at = (k - delays.q1(i)) % length;
    if (at < 0) at += length;
    *out = rows.d2(at, i);
  }
};

// A LinearBank stepped in its buffer 0: coefficients (r, m, n), buffers (size, n), the bank's columns.
struct Bank {
  Arr coeffs, v, out;
  std::vector<Py_ssize_t> cols;
  Py_ssize_t nx = 0, nu = 0, ny = 0, r = 0;

  void Step(Py_ssize_t n) const {
    const Py_ssize_t c0 = cols[0];
    for (Py_ssize_t row = 0; row < r; ++row) {
      for (Py_ssize_t i = 0; i < n; ++i) {
        double s = coeffs.d3(row, c0, i) * v.d2(c0, i);
        for (size_t t = 1; t < cols.size(); ++t) {
          const Py_ssize_t j = cols[t];
          s = s + coeffs.d3(row, j, i) * v.d2(j, i);
        }
        out.d2(row, i) = s;
      }
    }
    for (Py_ssize_t row = 0; row < nx; ++row)
      for (Py_ssize_t i = 0; i < n; ++i) v.d2(row, i) = out.d2(row, i);
  }
};

struct Slot {  // one tracking monitor kind of _Delays (its slot dict's arrays)
  int kind = 0;  // 0 TrackingIndicator, 1 least-squares DelayEstimate
  long settle = 0;
  Arr forget, settle_of, nw, tick, abort, warn, persist, num, den, c1, c2, m1, above, warned, hot, candidates,
      next_above;
  bool pending = false;
};

struct Kernel {
  std::vector<Py_buffer> held;
  Py_ssize_t n = 0, total = 0;
  Arr calib, th, fr, xr, x0, n_rows, z0_rows, rec_f, rec_z1, rec_z1d, rec_z1c, ctrl, demand, active, es, act0,
      warned;
  long degree = 0;
  Bank num, comp;
  Ring f_ring, z1d_ring, z1c_ring;
  std::vector<std::pair<Arr, Arr>> sense_obs, advance_obs;  // (trace rows, source column)
  double limit_low = 0.0, demand_limit = 0.0;
  int lock_mode = -1;  // -1 none, 0 phase variables, 1 cascade of lags, 2 no lag
  Arr ad, bd, y, ynew, alphas, d;
  Py_ssize_t lock_rows = 0;
  double x_low = 0.0, dx_low = 0.0;
  bool has_drive = false;
  Arr level, run, u_raw;
  double drive_low = 0.0;
  int64_t warn_low = 0;
  std::vector<Slot> slots;
  std::vector<double> scratch;

  ~Kernel() {
    for (Py_buffer& b : held) PyBuffer_Release(&b);
  }

  // The arrays the kernel only reads (the batch's sensors, the inputs, the constants).
  static bool ReadOnly(const char* name) {
    static const char* const kRead[] = {"th", "fr", "xr", "x0", "calib", "n_rows", "z0_rows", "sense_obs",
                                        "advance_obs", "u_raw", "level", "forget", "settle_of", "nw", "tick",
                                        "abort", "warn", "persist", "ad", "bd", "alphas"};
    for (const char* r : kRead)
      if (std::strcmp(r, name) == 0) return true;
    return false;
  }

  // The array at `key` of `spec` (or `object` itself if key is null): ndim dimensions, type, and dimension
  // sizes where given (>= 0).
  bool Get(PyObject* object, const char* name, Arr* out, int ndim, char type, Py_ssize_t d0 = -1,
           Py_ssize_t d1 = -1, Py_ssize_t d2 = -1) {
    Py_buffer view;
    if (PyObject_GetBuffer(object, &view, PyBUF_STRIDES | PyBUF_FORMAT) != 0) {
      PyErr_Format(PyExc_TypeError, "%s must be a numpy array", name);
      return false;
    }
    held.push_back(view);
    if (view.readonly && !ReadOnly(name)) {
      PyErr_Format(PyExc_ValueError, "%s must be writable", name);
      return false;
    }
    const char t = TypeOf(view);
    const Py_ssize_t want[3] = {d0, d1, d2};
    bool ok = view.ndim == ndim && (t == type || (type == 'w' && (t == 'i' || t == 'q')));
    for (int a = 0; ok && a < ndim; ++a) ok = want[a] < 0 || view.shape[a] == want[a];
    if (!ok) {
      PyErr_Format(PyExc_ValueError, "%s must be a %d-D array of type %c with the loop's shape", name, ndim,
                   type);
      return false;
    }
    out->p = static_cast<char*>(view.buf);
    out->ndim = ndim;
    out->type = t;
    for (int a = 0; a < ndim; ++a) {
      out->shape[a] = view.shape[a];
      out->strides[a] = view.strides[a];
    }
    return true;
  }

  // The item `key` of the spec `dict` (borrowed), or nullptr with a KeyError that names it.
  static PyObject* Item(PyObject* dict, const char* key) {
    PyObject* o = PyDict_GetItemString(dict, key);
    if (o == nullptr) PyErr_Format(PyExc_KeyError, "the lockstep kernel's spec lacks %s", key);
    return o;
  }

  bool Key(PyObject* dict, const char* key, Arr* out, int ndim, char type, Py_ssize_t d0 = -1,
           Py_ssize_t d1 = -1, Py_ssize_t d2 = -1) {
    PyObject* o = Item(dict, key);
    return o != nullptr && Get(o, key, out, ndim, type, d0, d1, d2);
  }

  static bool Number(PyObject* dict, const char* key, double* out) {
    PyObject* o = Item(dict, key);
    if (o == nullptr) return false;
    *out = PyFloat_AsDouble(o);
    return !PyErr_Occurred();
  }

  static bool Integer(PyObject* dict, const char* key, long* out) {
    PyObject* o = Item(dict, key);
    if (o == nullptr) return false;
    *out = PyLong_AsLong(o);
    return !PyErr_Occurred();
  }

  bool ParseBank(PyObject* spec, const char* key, Bank* b) {
    PyObject* t = Item(spec, key);
    long nx, nu, ny;
    PyObject *coeffs, *v, *out, *cols;
    if (t == nullptr || !PyArg_ParseTuple(t, "OOOOlll", &coeffs, &v, &out, &cols, &nx, &nu, &ny)) return false;
    b->nx = nx, b->nu = nu, b->ny = ny, b->r = nx + ny;
    const Py_ssize_t m = nx + nu, size = m > b->r ? m : b->r;
    if (!Get(coeffs, key, &b->coeffs, 3, 'd', b->r, m, n) || !Get(v, key, &b->v, 2, 'd', size, n) ||
        !Get(out, key, &b->out, 2, 'd', size, n))
      return false;
    Arr c;
    if (!Get(cols, key, &c, 1, 'q')) return false;
    for (Py_ssize_t j = 0; j < c.shape[0]; ++j) {
      const int64_t col = c.q1(j);
      if (col < 0 || col >= m) {
        PyErr_Format(PyExc_ValueError, "%s: column %lld out of range", key, static_cast<long long>(col));
        return false;
      }
      b->cols.push_back(static_cast<Py_ssize_t>(col));
    }
    if (b->cols.empty() || ny != 1) {
      PyErr_Format(PyExc_ValueError, "%s: a bank of one output with at least one column", key);
      return false;
    }
    return true;
  }

  bool ParseRing(PyObject* spec, const char* key, Ring* ring) {
    PyObject* t = PyDict_GetItemString(spec, key);
    if (t == nullptr || t == Py_None) return true;
    PyObject *rows, *delays;
    if (!PyArg_ParseTuple(t, "OO", &rows, &delays)) return false;
    if (!Get(rows, key, &ring->rows, 2, 'd', -1, n) || !Get(delays, key, &ring->delays, 1, 'q', n)) return false;
    ring->length = ring->rows.shape[0];
    for (Py_ssize_t i = 0; i < n; ++i) {
      if (ring->delays.q1(i) < 0 || ring->delays.q1(i) >= ring->length) {
        PyErr_Format(PyExc_ValueError, "%s: a delay outside the ring", key);
        return false;
      }
    }
    ring->on = true;
    return true;
  }

  bool ParseCopies(PyObject* spec, const char* key, std::vector<std::pair<Arr, Arr>>* out) {
    PyObject* list = PyDict_GetItemString(spec, key);
    if (list == nullptr || !PyList_Check(list)) {
      PyErr_Format(PyExc_TypeError, "%s must be a list of (rows, column)", key);
      return false;
    }
    for (Py_ssize_t j = 0; j < PyList_GET_SIZE(list); ++j) {
      PyObject *rows, *col;
      if (!PyArg_ParseTuple(PyList_GET_ITEM(list, j), "OO", &rows, &col)) return false;
      Arr a, b;
      if (!Get(rows, "an observable's trace rows", &a, 2, 'd', total + 1, n) || !Get(col, key, &b, 1, 'd', n))
        return false;
      out->emplace_back(a, b);
    }
    return true;
  }

  bool Parse(PyObject* spec) {
    long nl, totall;
    if (!Integer(spec, "n", &nl) || !Integer(spec, "total", &totall)) return false;
    n = nl, total = totall;
    if (!Key(spec, "calib", &calib, 2, 'd', -1, n)) return false;
    degree = static_cast<long>(calib.shape[0]);
    if (degree < 1) {
      PyErr_SetString(PyExc_ValueError, "calib must have at least one coefficient");
      return false;
    }
    if (!Key(spec, "th", &th, 1, 'd', n) || !Key(spec, "fr", &fr, 1, 'd', n) || !Key(spec, "xr", &xr, 1, 'd', n) ||
        !Key(spec, "x0", &x0, 1, 'd', n) || !Key(spec, "n_rows", &n_rows, 2, 'd', total, n) ||
        !Key(spec, "z0_rows", &z0_rows, 2, 'd', total, n) || !Key(spec, "rec_f", &rec_f, 2, 'd', total + 1, n) ||
        !Key(spec, "rec_z1", &rec_z1, 2, 'd', total + 1, n) ||
        !Key(spec, "rec_z1d", &rec_z1d, 2, 'd', total + 1, n) ||
        !Key(spec, "rec_z1c", &rec_z1c, 2, 'd', total + 1, n) || !Key(spec, "ctrl", &ctrl, 1, 'd', n) ||
        !Key(spec, "demand", &demand, 1, 'd', n) || !Key(spec, "active", &active, 1, '?', n) ||
        !Key(spec, "es", &es, 1, 'd', n) || !Key(spec, "act0", &act0, 1, 'd', n) ||
        !Key(spec, "warned", &warned, 2, 'w', n) || !Number(spec, "limit_low", &limit_low) ||
        !Number(spec, "demand_limit", &demand_limit))
      return false;
    if (!ParseBank(spec, "numerical", &num) || !ParseBank(spec, "compensator", &comp)) return false;
    if (num.nu != 2 || comp.nu != 1) {
      PyErr_SetString(PyExc_ValueError, "the numerical bank takes 2 inputs, the compensator 1");
      return false;
    }
    if (!ParseRing(spec, "f_ring", &f_ring) || !ParseRing(spec, "z1d_ring", &z1d_ring) ||
        !ParseRing(spec, "z1c_ring", &z1c_ring))
      return false;
    if (!ParseCopies(spec, "sense_obs", &sense_obs) || !ParseCopies(spec, "advance_obs", &advance_obs)) return false;
    PyObject* lock = PyDict_GetItemString(spec, "interlocks");
    if (lock != nullptr && lock != Py_None) {
      long mode;
      if (!Integer(lock, "mode", &mode) || !Number(lock, "x_low", &x_low) || !Number(lock, "dx_low", &dx_low) ||
          !Key(lock, "y", &y, 2, 'd', -1, n) || !Key(lock, "d", &d, 1, 'd', n))
        return false;
      lock_mode = static_cast<int>(mode);
      lock_rows = y.shape[0];
      if (lock_mode == 0) {
        if (!Key(lock, "ad", &ad, 3, 'd', lock_rows, lock_rows, n) || !Key(lock, "bd", &bd, 2, 'd', lock_rows, n) ||
            !Key(lock, "new", &ynew, 2, 'd', lock_rows, n))
          return false;
      } else if (lock_mode == 1) {
        if (!Key(lock, "alphas", &alphas, 2, 'd', lock_rows, n)) return false;
      } else if (lock_mode != 2) {
        PyErr_SetString(PyExc_ValueError, "interlocks mode must be 0, 1 or 2");
        return false;
      }
    }
    PyObject* drive = PyDict_GetItemString(spec, "drive");
    if (drive != nullptr && drive != Py_None) {
      long wl;
      if (!Key(drive, "level", &level, 1, 'd', n) || !Key(drive, "run", &run, 1, 'q', n) ||
          !Key(drive, "u_raw", &u_raw, 1, 'd', n) || !Number(drive, "low", &drive_low) ||
          !Integer(drive, "warn_low", &wl))
        return false;
      warn_low = wl;
      has_drive = true;
    }
    PyObject* tracking = PyDict_GetItemString(spec, "tracking");
    if (tracking != nullptr && tracking != Py_None) {
      if (!PyList_Check(tracking)) {
        PyErr_SetString(PyExc_TypeError, "tracking must be a list of slot dicts");
        return false;
      }
      if (PyList_GET_SIZE(tracking) > 30) {
        PyErr_SetString(PyExc_ValueError, "at most 30 tracking monitors");
        return false;
      }
      for (Py_ssize_t j = 0; j < PyList_GET_SIZE(tracking); ++j) {
        PyObject* s = PyList_GET_ITEM(tracking, j);
        Slot slot;
        long kind, settle;
        if (!Integer(s, "kind_code", &kind) || !Integer(s, "settle", &settle)) return false;
        slot.kind = static_cast<int>(kind);
        slot.settle = settle;
        if (!Key(s, "forget", &slot.forget, 1, 'd', n) || !Key(s, "settle_of", &slot.settle_of, 1, 'q', n) ||
            !Key(s, "nw", &slot.nw, 1, 'd', n) || !Key(s, "tick", &slot.tick, 1, 'd', n) ||
            !Key(s, "abort", &slot.abort, 1, 'd', n) || !Key(s, "warn", &slot.warn, 1, 'd', n) ||
            !Key(s, "persist", &slot.persist, 1, 'q', n) || !Key(s, "num", &slot.num, 1, 'd', n) ||
            !Key(s, "den", &slot.den, 1, 'd', n) || !Key(s, "c1", &slot.c1, 1, 'd', n) ||
            !Key(s, "c2", &slot.c2, 1, 'd', n) || !Key(s, "m1", &slot.m1, 1, 'd', n) ||
            !Key(s, "above", &slot.above, 1, 'q', n) || !Key(s, "warned", &slot.warned, 1, '?', n) ||
            !Key(s, "hot", &slot.hot, 1, '?', n) || !Key(s, "candidates", &slot.candidates, 1, '?', n) ||
            !Key(s, "next_above", &slot.next_above, 1, 'q', n))
          return false;
        slots.push_back(slot);
      }
    }
    scratch.assign(static_cast<size_t>(n), 0.0);
    return true;
  }

  // _Delays.step (the sums, then the judge), with the last tick's settle first. Bit 0: watch; bit j+1: slot
  // j's judge pending.
  long Tracking(long k) {
    long bits = 0;
    bool watch = false;
    for (size_t j = 0; j < slots.size(); ++j) {
      Slot& s = slots[j];
      if (s.pending)
        for (Py_ssize_t i = 0; i < n; ++i) s.above.q1(i) = s.next_above.q1(i);
      for (Py_ssize_t i = 0; i < n; ++i) {
        const double z1d = rec_z1d.d2(k, i), z1 = rec_z1.d2(k, i), f = s.forget.d1(i);
        double& num_ = s.num.d1(i);
        double& den_ = s.den.d1(i);
        if (s.kind == 0) {
          if (k >= 1) {
            const double c1 = s.c1.d1(i);
            double t1 = c1 * z1;
            const double t2 = s.m1.d1(i) * z1d;
            t1 = t1 - t2;
            t1 = t1 * 0.5;
            if (k >= 2) {
              num_ = num_ * f;
              num_ = num_ + t1;
              double u1 = c1 * c1;
              const double u2 = s.c2.d1(i) * z1d;
              u1 = u1 - u2;
              u1 = u1 * 0.5;
              den_ = den_ * f;
              den_ = den_ + u1;
            }
          }
          s.c2.d1(i) = s.c1.d1(i);
          s.c1.d1(i) = z1d;
          s.m1.d1(i) = z1;
        } else {
          if (k >= 1) {
            double t2 = z1d - s.c1.d1(i);
            double t1 = z1d - z1;
            t1 = t1 * t2;
            num_ = num_ * f;
            num_ = num_ + t1;
            t2 = t2 * t2;
            den_ = den_ * f;
            den_ = den_ + t2;
          }
          s.c1.d1(i) = z1d;
        }
      }
      // the judge
      bool any_now = false, any_hot = false;
      for (Py_ssize_t i = 0; i < n; ++i) {
        bool now = false;
        if (k >= s.settle) {
          const double t1 = s.nw.d1(i) * s.den.d1(i), num_ = s.num.d1(i);
          now = (num_ > t1 || num_ < -t1) && s.den.d1(i) > 0.0 && k >= s.settle_of.q1(i);
        }
        any_hot = any_hot || s.hot.b1(i);
        any_now = any_now || now;
        s.hot.set_b1(i, now);  // read again below as this tick's `now`
      }
      if (any_now) {
        bool any_candidate = false;
        for (Py_ssize_t i = 0; i < n; ++i) {
          const bool now = s.hot.b1(i);
          const double dd = (s.tick.d1(i) * s.num.d1(i)) / s.den.d1(i);
          const double size = std::fabs(dd);
          const bool over = now && size > s.abort.d1(i);
          const int64_t new_above = over ? s.above.q1(i) + 1 : 0;
          const bool cand = now && (new_above >= s.persist.q1(i) || (size > s.warn.d1(i) && !s.warned.b1(i)));
          s.candidates.set_b1(i, cand);
          s.next_above.q1(i) = new_above;
          any_candidate = any_candidate || cand;
        }
        watch = watch || any_candidate;
        s.pending = true;
        bits |= 1L << (j + 1);
      } else {
        if (any_hot)
          for (Py_ssize_t i = 0; i < n; ++i) s.above.q1(i) = 0;
        s.pending = false;
      }
    }
    return bits | (watch ? 1 : 0);
  }

  long Pre(long k) {
    const Py_ssize_t nn = n;
    // 1 sense: f = f_raw - p(theta) by Horner's rule
    for (Py_ssize_t i = 0; i < nn; ++i) {
      double h;
      if (degree > 1) {
        const double t = th.d1(i);
        h = calib.d2(0, i) * t;
        h = h + calib.d2(1, i);
        for (long c = 2; c < degree; ++c) {
          h = h * t;
          h = h + calib.d2(c, i);
        }
      } else {
        h = calib.d2(0, i);
      }
      rec_f.d2(k, i) = fr.d1(i) - h;
    }
    for (const auto& o : sense_obs)
      for (Py_ssize_t i = 0; i < nn; ++i) o.first.d2(k, i) = o.second.d1(i);
    // 2 w = f + n (delayed), 3 the numerical substructure
    for (Py_ssize_t i = 0; i < nn; ++i) {
      num.v.d2(num.nx, i) = z0_rows.d2(k, i);
      const double w = rec_f.d2(k, i) + n_rows.d2(k, i);
      if (f_ring.on)
        f_ring.Push(k, i, w, &num.v.d2(num.nx + 1, i));
      else
        num.v.d2(num.nx + 1, i) = w;
    }
    num.Step(nn);
    // 4 the compensator
    for (Py_ssize_t i = 0; i < nn; ++i) {
      const double z1d = num.out.d2(num.nx, i);
      rec_z1d.d2(k, i) = z1d;
      if (z1d_ring.on)
        z1d_ring.Push(k, i, z1d, &comp.v.d2(comp.nx, i));
      else
        comp.v.d2(comp.nx, i) = z1d;
    }
    comp.Step(nn);
    // 5 actuate
    for (Py_ssize_t i = 0; i < nn; ++i) {
      double z1c = comp.out.d2(comp.nx, i);
      if (!active.b1(i)) z1c = 0.0;
      rec_z1c.d2(k, i) = z1c;
      if (z1c_ring.on) {
        z1c_ring.Push(k, i, z1c, &demand.d1(i));
        ctrl.d1(i) = demand.d1(i);
      } else {
        ctrl.d1(i) = z1c;
      }
    }
    return slots.empty() ? 0 : Tracking(k);
  }

  // Bit 0: flagged, 1: the interlocks' watch, 2: the drive's watch.
  long Post(long k) {
    const Py_ssize_t nn = n;
    for (const auto& o : advance_obs)
      for (Py_ssize_t i = 0; i < nn; ++i) o.first.d2(k, i) = o.second.d1(i);
    bool x_out = false, z_out = false, es_on = false, act_bad = false, warn_on = false;
    for (Py_ssize_t i = 0; i < nn; ++i) {
      double x = xr.d1(i) - x0.d1(i);
      if (!active.b1(i)) x = 0.0;
      rec_z1.d2(k + 1, i) = x;
      x_out = x_out || !(x <= limit_low && x >= -limit_low);
      const double z = rec_z1c.d2(k, i);
      z_out = z_out || !(z < demand_limit && z > -demand_limit);
      es_on = es_on || es.d1(i) != 0.0;
      act_bad = act_bad || !(std::fabs(act0.d1(i)) <= 1e300);
      for (Py_ssize_t w = 0; w < warned.shape[1]; ++w) warn_on = warn_on || warned.nonzero2(i, w);
    }
    bool watch = false;
    if (lock_mode >= 0) {
      bool out = false;
      for (Py_ssize_t i = 0; i < nn; ++i) {
        const double z = rec_z1c.d2(k, i);
        double dd;
        if (lock_mode == 0) {
          for (Py_ssize_t row = 0; row < lock_rows; ++row) {
            double s = ad.d3(row, 0, i) * y.d2(0, i);
            for (Py_ssize_t j = 1; j < lock_rows; ++j) s = s + ad.d3(row, j, i) * y.d2(j, i);
            s = s + bd.d2(row, i) * z;
            ynew.d2(row, i) = s;
          }
          dd = ynew.d2(0, i) - y.d2(0, i);
          for (Py_ssize_t row = 0; row < lock_rows; ++row) y.d2(row, i) = ynew.d2(row, i);
        } else if (lock_mode == 1) {
          double u = z;
          dd = 0.0;
          for (Py_ssize_t s = 0; s < lock_rows; ++s) {
            dd = u - y.d2(s, i);
            y.d2(s, i) = y.d2(s, i) + alphas.d2(s, i) * dd;
            u = y.d2(s, i);
          }
          if (lock_rows == 0) dd = d.d1(i);
        } else {
          dd = z - y.d2(0, i);
          y.d2(0, i) = z;
        }
        d.d1(i) = dd;
        out = out || !(z <= x_low && z >= -x_low && dd <= dx_low && dd >= -dx_low);
      }
      watch = out;
    }
    bool drive_watch = false;
    if (has_drive) {
      bool fast = true;
      for (Py_ssize_t i = 0; i < nn; ++i) {
        const double u = u_raw.d1(i);
        fast = fast && u < drive_low && u > -drive_low;
      }
      int64_t biggest = 0;
      for (Py_ssize_t i = 0; i < nn; ++i) {
        const double u = u_raw.d1(i), lv = level.d1(i);
        int64_t r = run.q1(i);
        if (u >= lv)
          r = (r > 0 ? r : 0) + 1;
        else if (u <= -lv)
          r = (r < 0 ? r : 0) - 1;
        else
          r = 0;
        run.q1(i) = r;
        const int64_t a = r < 0 ? -r : r;
        biggest = a > biggest ? a : biggest;
      }
      drive_watch = !fast && biggest > warn_low;
    }
    const bool flagged = z_out || es_on || act_bad || x_out || warn_on;
    return (flagged ? 1 : 0) | (watch ? 2 : 0) | (drive_watch ? 4 : 0);
  }
};

const char kCapsule[] = "milsim.plugin._lockstep.Kernel";

void Destroy(PyObject* capsule) {
  delete static_cast<Kernel*>(PyCapsule_GetPointer(capsule, kCapsule));
}

PyObject* Make(PyObject*, PyObject* spec) {
  if (!PyDict_Check(spec)) {
    PyErr_SetString(PyExc_TypeError, "make takes the loop's arrays as a dict");
    return nullptr;
  }
  Kernel* kernel = new Kernel();
  if (!kernel->Parse(spec)) {
    delete kernel;
    return nullptr;
  }
  PyObject* capsule = PyCapsule_New(kernel, kCapsule, Destroy);
  if (capsule == nullptr) delete kernel;
  return capsule;
}

Kernel* Args(PyObject* const* args, Py_ssize_t nargs, long* k) {
  if (nargs != 2) {
    PyErr_SetString(PyExc_TypeError, "takes (kernel, k)");
    return nullptr;
  }
  Kernel* kernel = static_cast<Kernel*>(PyCapsule_GetPointer(args[0], kCapsule));
  if (kernel == nullptr) return nullptr;
  *k = PyLong_AsLong(args[1]);
  if (*k == -1 && PyErr_Occurred()) return nullptr;
  if (*k < 0 || *k >= kernel->total) {
    PyErr_Format(PyExc_ValueError, "tick k must be in [0, %zd), got %ld", kernel->total, *k);
    return nullptr;
  }
  return kernel;
}

PyObject* Pre(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
  long k;
  Kernel* kernel = Args(args, nargs, &k);
  return kernel == nullptr ? nullptr : PyLong_FromLong(kernel->Pre(k));
}

PyObject* Post(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
  long k;
  Kernel* kernel = Args(args, nargs, &k);
  return kernel == nullptr ? nullptr : PyLong_FromLong(kernel->Post(k));
}

PyMethodDef kMethods[] = {
    {"make", Make, METH_O, "make(spec) -> kernel: the loop's arrays (milsim.batch_loop._compiled_spec)."},
    {"pre", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(Pre)), METH_FASTCALL,
     "pre(kernel, k) -> bits: the tick up to the demand in ctrl, and the tracking monitors' sums and judge "
     "(bit 0: watch, bit j + 1: slot j pending)."},
    {"post", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(Post)), METH_FASTCALL,
     "post(kernel, k) -> bits: after Batch.step, the observables, z1, the interlocks and the reductions "
     "(bit 0: flagged, 1: interlock watch, 2: drive watch)."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_lockstep",
                       "The per-tick vector work of milsim.batch_loop.run_lockstep (lockstep_kernel.cc).", -1,
                       kMethods, nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__lockstep(void) { return PyModule_Create(&kModule); }
