// XLA FFI handler: a block of SARSA(lambda) learners with sparse (ring-buffer) traces on CPU.
//
// The same arithmetic as the pure-JAX learner (jaxlrl/rl/learners.py: learner_step with
// impl="sparse", algorithm="sarsa"), step for step and in the same float order, so the two
// give bit-identical Q-tables, curves and states (tested in tests/test_rl_native.py):
//
//   s2, r, term = env_step(s, a)             (a blocked move stays, reward[s] + penalty[s2])
//   w0, w1 = draw_words(key, ep * max_steps + t + 1)       (threefry fold_in, or the hash)
//   a2 = egreedy(Q[s2], w0, eps[ep]);  delta = (r + (term ? 0 : gamma Q[s2, a2])) - Q[s, a]
//   ring: (replacing: zero the slots holding (s, a)); slot ptr <- (s, a, 1)
//   for k = 0..K-1 (index order, as XLA's scatter-add): Q[s_k, a_k] += (alpha delta) e_k
//   e *= (end ? 0 : gamma lambda);  ptr = (ptr + 1) mod K
//   a0 = egreedy(Q[start], w1, eps[ep + end]);  episode bookkeeping as in _advance.
//
// What makes it cheaper than the lockstep XLA loop: each learner runs its own steps to
// ep_end with no masked no-op steps, no per-step gathers over the batch, and only the ring
// slots written since its episode began are visited (every other slot holds e = 0 exactly,
// since the trace decay is 0 on the step that ends an episode, and Q + alpha delta * 0 == Q:
// adding +-0 changes no value; only a Q of -0, from q_init = -0.0, could turn +0 in the
// reference, an equal value), which skips no non-zero term. That holds for a finite step only:
// once a learner's Q-table has overflowed (inf, then NaN: accumulating traces diverge when
// alpha times a pair's summed trace passes 2, e.g. alpha = .5, gamma lambda = .94 on a learner
// pacing between two states), step * 0 is NaN and the reference writes it to the pairs of
// every slot, live or not; the kernel then visits all K slots in index order as well. Argmax
// ranks NaN first, as XLA's does (ArgmaxFrom). Learners are independent, so they
// are split over `threads` worker threads (an atomic counter hands out learners); results
// do not depend on the split.
//
// Built and loaded at run time by jaxlrl/rl/native.py (c++ and the FFI headers that ship
// with jaxlib), compiled with -ffp-contract=off so that no multiply-add is fused (XLA does
// not fuse them either: jaxlrl.rl.learners._bootstrap).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <system_error>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

inline uint32_t LowBias32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7FEB352Du;
  x ^= x >> 15;
  x *= 0x846CA68Bu;
  return x ^ (x >> 16);
}

inline uint32_t Rotl(uint32_t v, int r) { return (v << r) | (v >> (32 - r)); }

// Threefry-2x32 with 20 rounds (Salmon et al. 2011; jax.random's threefry2x32 primitive).
inline void Threefry2x32(uint32_t k0, uint32_t k1, uint32_t x0, uint32_t x1, uint32_t* y0,
                         uint32_t* y1) {
  static constexpr int kRot[2][4] = {{13, 15, 26, 6}, {17, 29, 16, 24}};
  const uint32_t ks[3] = {k0, k1, k0 ^ k1 ^ 0x1BD11BDAu};
  x0 += ks[0];
  x1 += ks[1];
  for (int i = 0; i < 5; ++i) {
    const int* rot = kRot[i % 2];
    for (int j = 0; j < 4; ++j) {
      x0 += x1;
      x1 = Rotl(x1, rot[j]);
      x1 ^= x0;
    }
    x0 += ks[(i + 1) % 3];
    x1 += ks[(i + 2) % 3] + static_cast<uint32_t>(i + 1);
  }
  *y0 = x0;
  *y1 = x1;
}

// jaxlrl.rl.draw_words: threefry = key data of jax.random.fold_in(key, counter).
inline void Words(bool threefry, uint32_t k0, uint32_t k1, uint32_t counter, uint32_t* w0,
                  uint32_t* w1) {
  if (threefry) {
    Threefry2x32(k0, k1, 0u, counter, w0, w1);
    return;
  }
  *w0 = LowBias32(k0 ^ LowBias32(counter ^ k1));
  *w1 = LowBias32(*w0 ^ (k1 + 0x9E3779B9u));
}

// jnp.argmax over row[first], row[first + 1], ... (cyclic, A entries): the first maximum, or
// the first NaN when there is one (XLA's argmax ranks NaN above every number). A learner whose
// Q-table overflowed (accumulating traces with a large alpha * sum of traces diverge) has NaN
// entries; a plain `>` scan would skip them where the reference picks them.
template <typename T>
inline int32_t ArgmaxFrom(const T* row, int32_t A, int32_t first) {
  int32_t best = first;
  T bv = row[first];
  if (std::isnan(bv)) return best;
  for (int32_t i = 1; i < A; ++i) {
    int32_t b = first + i;
    if (b >= A) b -= A;
    const T v = row[b];
    if (std::isnan(v)) return b;
    if (v > bv) {
      bv = v;
      best = b;
    }
  }
  return best;
}

// jaxlrl.rl.egreedy: explore iff u < eps, else the first maximum in cyclic order from a_rand.
template <typename T>
inline int32_t EGreedy(const T* row, int32_t A, uint32_t w, float eps) {
  const int32_t a_rand = static_cast<int32_t>(w % static_cast<uint32_t>(A));
  const float u = static_cast<float>(w >> 8) * 5.9604644775390625e-08f;  // 2^-24
  if (u < eps) return a_rand;
  return ArgmaxFrom(row, A, a_rand);
}

template <typename T>
struct Block {
  // learner state [B, ...] (outputs, updated in place)
  T* q;         // [B, S, A]
  int32_t* ts;  // [B, K]
  int32_t* ta;  // [B, K]
  T* te;        // [B, K]
  int32_t* ptr;
  int32_t* s;
  int32_t* a;
  int32_t* t;
  int32_t* ep;
  T* ret;
  int32_t* steps;  // [B, E]
  T* returns;      // [B, E]
  // read-only
  const uint32_t* keys;  // [B, 2]
  const int32_t* tidx;
  const int32_t* starts;
  const int32_t* next_state;  // [S, A]
  const T* reward;            // [T, S]
  const bool* terminal;
  const bool* blocked;
  const T* penalty;
  const float* eps;  // [E + 1]
  int32_t ep_end;
  int64_t B, S, A, K, E;
  int32_t max_steps;
  T alpha, gamma, gl;
  bool replacing, threefry;
};

// Per-thread scratch: the ring's flat Q indices s_k * A + a_k and its traces, contiguous.
template <typename T>
struct Scratch {
  std::vector<int32_t> idx;
  std::vector<T> e;
};

// Q[idx_k] += step e_k for k in [lo, hi), in index order (XLA's scatter-add order).
template <typename T>
inline void AddTraces(T* __restrict q, const int32_t* __restrict idx, const T* __restrict e,
                      int32_t lo, int32_t hi, T step) {
  for (int32_t k = lo; k < hi; ++k) q[idx[k]] += step * e[k];
}

template <typename T>
inline void Decay(T* __restrict e, int32_t lo, int32_t hi, T decay) {
  for (int32_t k = lo; k < hi; ++k) e[k] *= decay;
}

template <typename T>
void RunLearner(const Block<T>& j, int64_t b, Scratch<T>* scratch) {
  const int32_t A = static_cast<int32_t>(j.A), K = static_cast<int32_t>(j.K);
  T* q = j.q + b * j.S * j.A;
  int32_t* ts = j.ts + b * j.K;
  int32_t* ta = j.ta + b * j.K;
  T* te_out = j.te + b * j.K;
  int32_t* idx = scratch->idx.data();
  T* te = scratch->e.data();
  for (int32_t k = 0; k < K; ++k) {
    idx[k] = ts[k] * A + ta[k];
    te[k] = te_out[k];
  }
  int32_t ptr = j.ptr[b], s = j.s[b], a = j.a[b], t = j.t[b], ep = j.ep[b];
  T ret = j.ret[b];
  const int64_t toff = static_cast<int64_t>(j.tidx[b]) * j.S;
  const T* reward = j.reward + toff;
  const bool* terminal = j.terminal + toff;
  const bool* blocked = j.blocked + toff;
  const T* penalty = j.penalty + toff;
  const uint32_t k0 = j.keys[2 * b], k1 = j.keys[2 * b + 1];
  const int32_t start = j.starts[b];
  const int32_t E = static_cast<int32_t>(j.E);
  const T zero = T(0), one = T(1);
  while (ep < j.ep_end) {
    int32_t s2 = j.next_state[static_cast<int64_t>(s) * A + a];
    T r;
    if (blocked[s2]) {
      r = reward[s] + penalty[s2];
      s2 = s;
    } else {
      r = reward[s2];
    }
    const bool term = terminal[s2];
    const bool end = term || (t + 1 >= j.max_steps);
    uint32_t w0, w1;
    Words(j.threefry, k0, k1, static_cast<uint32_t>(ep * j.max_steps + t + 1), &w0, &w1);
    const T* row2 = q + static_cast<int64_t>(s2) * A;
    const int32_t a2 = EGreedy(row2, A, w0, j.eps[ep]);
    const T boot = term ? zero : j.gamma * row2[a2];
    const int32_t sa = s * A + a;
    const T delta = (r + boot) - q[sa];
    const T step = j.alpha * delta;
    // live slots: the n most recent, ptr - n + 1 .. ptr (mod K); the rest hold e == 0
    const int32_t n = std::min(t + 1, K);
    int32_t lo = ptr - n + 1, lo2 = K;  // [max(lo, 0), ptr] and, when wrapped, [lo + K, K)
    if (lo < 0) {
      lo2 = lo + K;
      lo = 0;
    }
    if (j.replacing) {
      for (int32_t k = lo; k <= ptr; ++k)
        if (idx[k] == sa) te[k] = zero;
      for (int32_t k = lo2; k < K; ++k)
        if (idx[k] == sa) te[k] = zero;
    }
    ts[ptr] = s;
    ta[ptr] = a;
    idx[ptr] = sa;
    te[ptr] = one;
    if (std::isfinite(step)) {
      AddTraces(q, idx, te, lo, ptr + 1, step);
      AddTraces(q, idx, te, lo2, K, step);
    } else {  // step * 0 is NaN: the reference's dead slots (e == 0) turn their pairs NaN too
      AddTraces(q, idx, te, 0, K, step);
    }
    if (end) {  // decay 0: every slot is cleared
      std::fill(te, te + K, zero);
    } else {
      Decay(te, lo, ptr + 1, j.gl);
      Decay(te, lo2, K, j.gl);
    }
    ptr = ptr + 1 == K ? 0 : ptr + 1;
    const T ret1 = ret + r;
    if (end) {
      const int32_t i = std::min(ep, E - 1);
      j.steps[b * j.E + i] = t + 1;
      j.returns[b * j.E + i] = ret1;
      a = EGreedy(q + static_cast<int64_t>(start) * A, A, w1, j.eps[ep + 1]);
      ++ep;
      s = start;
      t = 0;
      ret = zero;
    } else {
      s = s2;
      a = a2;
      ++t;
      ret = ret1;
    }
  }
  std::copy(te, te + K, te_out);
  j.ptr[b] = ptr;
  j.s[b] = s;
  j.a[b] = a;
  j.t[b] = t;
  j.ep[b] = ep;
  j.ret[b] = ret;
}

template <typename T>
void RunBlock(const Block<T>& j, int64_t threads) {
  std::atomic<int64_t> next{0};
  auto work = [&j, &next]() {
    Scratch<T> scratch{std::vector<int32_t>(j.K), std::vector<T>(j.K)};
    for (int64_t b; (b = next.fetch_add(1, std::memory_order_relaxed)) < j.B;)
      RunLearner(j, b, &scratch);
  };
  threads = std::max<int64_t>(1, std::min(threads, j.B));
  std::vector<std::thread> pool;
  for (int64_t i = 1; i < threads; ++i) {
    try {
      pool.emplace_back(work);
    } catch (const std::system_error&) {
      break;  // fewer threads: the same results
    }
  }
  work();
  for (auto& th : pool) th.join();
}

// Argument order (see jaxlrl/rl/native.py: sarsa_block):
//   0 q, 1 ts, 2 ta, 3 te, 4 ptr, 5 s, 6 a, 7 t, 8 ep, 9 ret, 10 steps, 11 returns  (state)
//   12 keys, 13 tidx, 14 starts, 15 next_state, 16 reward, 17 terminal, 18 blocked,
//   19 penalty, 20 eps, 21 ep_end
// Results: the 12 state buffers (aliased to arguments 0..11).
constexpr int kState = 12;
constexpr int kArgs = 22;

template <typename T>
ffi::Error SarsaBlock(ffi::RemainingArgs args, ffi::RemainingRets rets, double alpha,
                      double gamma, double gl, int32_t max_steps, bool replacing,
                      bool threefry, int64_t threads) {
  if (args.size() != kArgs || rets.size() != kState)
    return ffi::Error::InvalidArgument("jaxlrl sarsa_block: wrong number of buffers");
  std::vector<ffi::AnyBuffer> in;
  for (int i = 0; i < kArgs; ++i) {
    auto b = args.get<ffi::AnyBuffer>(i);
    if (!b.has_value()) return ffi::Error::InvalidArgument("jaxlrl sarsa_block: bad argument");
    in.push_back(*b);
  }
  std::vector<ffi::AnyBuffer> out;
  for (int i = 0; i < kState; ++i) {
    auto b = rets.get<ffi::AnyBuffer>(i);
    if (!b.has_value()) return ffi::Error::InvalidArgument("jaxlrl sarsa_block: bad result");
    out.push_back(**b);
  }
  for (int i = 0; i < kState; ++i) {  // XLA may hand distinct buffers despite the alias
    if (out[i].untyped_data() != in[i].untyped_data())
      std::memcpy(out[i].untyped_data(), in[i].untyped_data(), in[i].size_bytes());
  }
  auto qd = in[0].dimensions();
  auto kd = in[1].dimensions();
  auto sd = in[10].dimensions();
  if (qd.size() != 3 || kd.size() != 2 || sd.size() != 2)
    return ffi::Error::InvalidArgument("jaxlrl sarsa_block: expected q [B, S, A], trace [B, K]");
  Block<T> j;
  j.B = qd[0];
  j.S = qd[1];
  j.A = qd[2];
  j.K = kd[1];
  j.E = sd[1];
  if (j.B == 0) return ffi::Error::Success();
  if (static_cast<int64_t>(in[20].element_count()) != j.E + 1)
    return ffi::Error::InvalidArgument("jaxlrl sarsa_block: eps must be [E + 1]");
  j.q = out[0].typed_data<T>();
  j.ts = out[1].typed_data<int32_t>();
  j.ta = out[2].typed_data<int32_t>();
  j.te = out[3].typed_data<T>();
  j.ptr = out[4].typed_data<int32_t>();
  j.s = out[5].typed_data<int32_t>();
  j.a = out[6].typed_data<int32_t>();
  j.t = out[7].typed_data<int32_t>();
  j.ep = out[8].typed_data<int32_t>();
  j.ret = out[9].typed_data<T>();
  j.steps = out[10].typed_data<int32_t>();
  j.returns = out[11].typed_data<T>();
  j.keys = in[12].typed_data<uint32_t>();
  j.tidx = in[13].typed_data<int32_t>();
  j.starts = in[14].typed_data<int32_t>();
  j.next_state = in[15].typed_data<int32_t>();
  j.reward = in[16].typed_data<T>();
  j.terminal = in[17].typed_data<bool>();
  j.blocked = in[18].typed_data<bool>();
  j.penalty = in[19].typed_data<T>();
  j.eps = in[20].typed_data<float>();
  j.ep_end = *in[21].typed_data<int32_t>();
  j.max_steps = max_steps;
  j.alpha = static_cast<T>(alpha);
  j.gamma = static_cast<T>(gamma);
  j.gl = static_cast<T>(gl);
  j.replacing = replacing;
  j.threefry = threefry;
  RunBlock(j, threads);
  return ffi::Error::Success();
}

// jaxlrl.rl.batch._greedy for every learner: the greedy path (argmax, ties: lowest action)
// of L states from the start (-1 after a terminal state) and its discounted return
// sum_t gamma^t r_t, accumulated as ret + disc * r (fused when `fma`, as XLA fuses it).
template <typename T>
ffi::Error Greedy(ffi::RemainingArgs args, ffi::RemainingRets rets, double gamma, bool fma) {
  if (args.size() != 8 || rets.size() != 2)
    return ffi::Error::InvalidArgument("jaxlrl greedy: wrong number of buffers");
  std::vector<ffi::AnyBuffer> in;
  for (int i = 0; i < 8; ++i) {
    auto b = args.get<ffi::AnyBuffer>(i);
    if (!b.has_value()) return ffi::Error::InvalidArgument("jaxlrl greedy: bad argument");
    in.push_back(*b);
  }
  auto path_r = rets.get<ffi::AnyBuffer>(0);
  auto ret_r = rets.get<ffi::AnyBuffer>(1);
  if (!path_r.has_value() || !ret_r.has_value())
    return ffi::Error::InvalidArgument("jaxlrl greedy: bad result");
  auto qd = in[0].dimensions();
  auto pd = (**path_r).dimensions();
  if (qd.size() != 3 || pd.size() != 2)
    return ffi::Error::InvalidArgument("jaxlrl greedy: expected q [B, S, A], path [B, L]");
  const int64_t B = qd[0], S = qd[1], A = qd[2], L = pd[1];
  const T* q = in[0].typed_data<T>();
  const int32_t* tidx = in[1].typed_data<int32_t>();
  const int32_t* starts = in[2].typed_data<int32_t>();
  const int32_t* next_state = in[3].typed_data<int32_t>();
  const T* rewards = in[4].typed_data<T>();
  const bool* terminals = in[5].typed_data<bool>();
  const bool* blockeds = in[6].typed_data<bool>();
  const T* penalties = in[7].typed_data<T>();
  int32_t* path = (**path_r).typed_data<int32_t>();
  T* ret_out = (**ret_r).typed_data<T>();
  const T g = static_cast<T>(gamma);
  for (int64_t b = 0; b < B; ++b) {
    const T* qb = q + b * S * A;
    const int64_t off = static_cast<int64_t>(tidx[b]) * S;
    const T* reward = rewards + off;
    const bool* terminal = terminals + off;
    const bool* blocked = blockeds + off;
    const T* penalty = penalties + off;
    int32_t* pb = path + b * L;
    int32_t s = starts[b];
    bool done = terminal[s];
    T ret = T(0), disc = T(1);
    pb[0] = s;
    for (int64_t i = 1; i < L; ++i) {
      if (done) {
        pb[i] = -1;
        continue;
      }
      const T* row = qb + static_cast<int64_t>(s) * A;
      const int32_t a = ArgmaxFrom(row, static_cast<int32_t>(A), 0);
      int32_t s2 = next_state[static_cast<int64_t>(s) * A + a];
      T r;
      if (blocked[s2]) {
        r = reward[s] + penalty[s2];
        s2 = s;
      } else {
        r = reward[s2];
      }
      ret = fma ? std::fma(disc, r, ret) : ret + disc * r;
      disc = disc * g;
      pb[i] = s2;
      s = s2;
      done = terminal[s2];
    }
    ret_out[b] = ret;
  }
  return ffi::Error::Success();
}

auto GreedyBinding() {
  return ffi::Ffi::Bind().RemainingArgs().RemainingRets().Attr<double>("gamma").Attr<bool>(
      "fma");
}

auto Binding() {
  return ffi::Ffi::Bind()
      .RemainingArgs()
      .RemainingRets()
      .Attr<double>("alpha")
      .Attr<double>("gamma")
      .Attr<double>("gl")
      .Attr<int32_t>("max_steps")
      .Attr<bool>("replacing")
      .Attr<bool>("threefry")
      .Attr<int64_t>("threads");
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_sarsa_block_f32, SarsaBlock<float>, Binding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_sarsa_block_f64, SarsaBlock<double>, Binding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_greedy_f32, Greedy<float>, GreedyBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_greedy_f64, Greedy<double>, GreedyBinding());
