// XLA FFI handlers for the Gaussian-process negative log-likelihood on CPU, and the
// recursive blocked Cholesky / triangular inverse / L^T L routines they are built on.
//
//   L = D/2 ln|K| + 1/2 tr(K^-1 R R^T) + N D/2 ln 2pi,
//   dL/dK = G = 1/2 (D K^-1 - K^-1 R R^T K^-1),  dL/dR = K^-1 R.
//
// Built and loaded at run time by jaxlrl/latent/native.py (c++ and the FFI headers that
// ship with jaxlib; nothing is linked). The BLAS/LAPACK routines are SciPy's OpenBLAS,
// whose function pointers (scipy.linalg.cython_blas / cython_lapack) are handed over by
// jaxlrl_set_blas before any handler is registered. The handlers work in place on XLA's
// buffers and never touch Python, so they hold no GIL and copy nothing but R.
//
// Layout. XLA passes row-major buffers. A row-major K read column-major is K^T, so the
// column-major lower triangle ('L') is K's upper triangle: K is read from its upper
// triangle only, and the K-gradient is returned upper-triangular (row-major): 2 G_ij above
// the diagonal, G_ii on it, zeros below. A row-major R [N, D] read column-major is R^T
// [D, N]; alpha = K^-1 R is formed as R^T K^-1 with right-side BLAS calls, so nothing is
// ever transposed.
//
// Why recursive blocked factorisations: OpenBLAS's potrf/trtri/lauum reach 25-38 GFLOP/s
// on two cores at N = 1200 while its dgemm/dsyrk reach ~85. Splitting in halves down to
// kBlock puts nearly all flops in dsyrk/dtrsm/dtrmm (the ReLAPACK scheme: Peise &
// Bientinesi, "Recursive algorithms for dense linear algebra: the ReLAPACK collection",
// 2017), which measured 1.3-1.5x faster than the LAPACK routines here.
//
// The RBF kernel fused in (jaxlrl.latent.likelihood.gp_nll_rbf, the GPLVM's observation
// term): jaxlrl_gp_value_grad_packed leaves K in the strict upper (column-major) triangle,
// which no routine here writes, and 2G in the lower one; jaxlrl_rbf_vjp reads the pairs of
// both in one pass to the kernel's gradients (dX, d log v, d log gamma, bias, diagonal), so
// XLA neither copies K for the kernel's VJP nor makes its own N^2 passes.
//
// Batching (vmap_method="broadcast_all"): every leading axis is a batch axis and the
// handlers loop over it. A failed Cholesky (K not positive definite) or a non-finite
// result gives a NaN value, gradient and alpha for that element; callers test isfinite.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <system_error>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using potrf_t = void(char* uplo, int* n, double* a, int* lda, int* info);  // also lauum
using trtri_t = void(char* uplo, char* diag, int* n, double* a, int* lda, int* info);
using trsm_t = void(char* side, char* uplo, char* transa, char* diag, int* m, int* n,
                    double* alpha, double* a, int* lda, double* b, int* ldb);  // also trmm
using syrk_t = void(char* uplo, char* trans, int* n, int* k, double* alpha, double* a,
                    int* lda, double* beta, double* c, int* ldc);
using symm_t = void(char* side, char* uplo, int* m, int* n, double* alpha, double* a,
                    int* lda, double* b, int* ldb, double* beta, double* c, int* ldc);

potrf_t* g_potrf = nullptr;
trtri_t* g_trtri = nullptr;
potrf_t* g_lauum = nullptr;
trsm_t* g_trsm = nullptr;
trsm_t* g_trmm = nullptr;
syrk_t* g_syrk = nullptr;
symm_t* g_symm = nullptr;
// The BLAS thread count is never touched here: OpenBLAS's setting is process-wide (it is
// SciPy's and the user's too), so the host sets it around the calls that need another
// count (jaxlrl.latent.likelihood.blas_threads, a threadpoolctl context) and restores it.

constexpr int kBlock = 64;  // below this the LAPACK routine itself runs
constexpr double kLog2Pi = 1.8378770664093453;
char kL = 'L', kR = 'R', kT = 'T', kN = 'N';

// The 2 x 2 block split [[A11, .], [A21, A22]] of an n x n column-major array: A11 is
// n1 x n1 (about half, a multiple of 8), A21 n2 x n1, A22 n2 x n2.
struct Halves {
  int n1, n2;
  double* a21;
  double* a22;
};

Halves Split(double* a, int n, int lda) {
  int n1 = n >= 32 ? (n / 2 + 7) / 8 * 8 : n / 2;
  return Halves{n1, n - n1, a + n1, a + static_cast<int64_t>(n1) * lda + n1};
}

// Lower Cholesky factor in place (column-major, leading dimension lda). Returns LAPACK's
// info: 0, or the order of the first non-positive-definite leading minor.
int Potrf(double* a, int n, int lda) {
  int info = 0;
  if (n <= kBlock) {
    g_potrf(&kL, &n, a, &lda, &info);
    return info;
  }
  auto [n1, n2, a21, a22] = Split(a, n, lda);
  double one = 1.0, minus_one = -1.0;
  if (int i = Potrf(a, n1, lda)) return i;
  g_trsm(&kR, &kL, &kT, &kN, &n2, &n1, &one, a, &lda, a21, &lda);  // L21 = A21 L11^-T
  g_syrk(&kL, &kN, &n2, &n1, &minus_one, a21, &lda, &one, a22, &lda);  // A22 -= L21 L21^T
  int i = Potrf(a22, n2, lda);
  return i ? i + n1 : 0;
}

// Inverse of a non-unit lower-triangular matrix in place:
// [[L11, 0], [L21, L22]]^-1 = [[W11, 0], [-W22 L21 W11, W22]].
int Trtri(double* a, int n, int lda) {
  int info = 0;
  if (n <= kBlock) {
    g_trtri(&kL, &kN, &n, a, &lda, &info);
    return info;
  }
  auto [n1, n2, a21, a22] = Split(a, n, lda);
  double one = 1.0, minus_one = -1.0;
  if (int i = Trtri(a, n1, lda)) return i;
  if (int i = Trtri(a22, n2, lda)) return i + n1;
  g_trmm(&kR, &kL, &kN, &kN, &n2, &n1, &minus_one, a, &lda, a21, &lda);  // -L21 W11
  g_trmm(&kL, &kL, &kN, &kN, &n2, &n1, &one, a22, &lda, a21, &lda);      // W22 (...)
  return 0;
}

// W^T W of a lower-triangular W, in place (lower triangle), as LAPACK's lauum('L').
void Lauum(double* a, int n, int lda) {
  int info = 0;
  if (n <= kBlock) {
    g_lauum(&kL, &n, a, &lda, &info);
    return;
  }
  auto [n1, n2, a21, a22] = Split(a, n, lda);
  double one = 1.0;
  Lauum(a, n1, lda);
  g_syrk(&kL, &kT, &n1, &n2, &one, a21, &lda, &one, a, &lda);       // += W21^T W21
  g_trmm(&kL, &kL, &kT, &kN, &n2, &n1, &one, a22, &lda, a21, &lda);  // W22^T W21
  Lauum(a22, n2, lda);
}

void FillNaN(double* p, int64_t count) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int64_t i = 0; i < count; ++i) p[i] = nan;
}

// One element. k: row-major N x N (upper triangle read); work: N x N output, may alias k;
// alpha: row-major N x D output (alpha = K^-1 R).
// packed (with grad): the column-major strict upper triangle keeps K (never written: every
// routine works on the lower one) and the lower one, diagonal included, holds 2G; the RBF
// VJP (RbfVjp) reads both in one pass.
void GpElement(const double* k, const double* r, double* value, double* work,
               double* alpha, int n, int d, bool grad, bool packed = false) {
  const int64_t nn = static_cast<int64_t>(n) * n;
  const int64_t nd = static_cast<int64_t>(n) * d;
  if (work != k) std::memcpy(work, k, sizeof(double) * nn);
  int ld = n, ldr = d;
  double one = 1.0, zero = 0.0;
  if (Potrf(work, n, ld) != 0) {
    *value = std::numeric_limits<double>::quiet_NaN();
    FillNaN(work, nn);
    FillNaN(alpha, nd);
    return;
  }
  double logdet = 0.0;
  for (int64_t i = 0; i < n; ++i) logdet += std::log(work[i * n + i]);
  logdet *= 2.0;
  if (!grad) {
    // X L^T = R^T -> X = R^T L^-T; Z L = X -> Z = R^T K^-1 = alpha^T
    std::memcpy(alpha, r, sizeof(double) * nd);
    if (d > 0) {
      g_trsm(&kR, &kL, &kT, &kN, &ldr, &ld, &one, work, &ld, alpha, &ldr);
      g_trsm(&kR, &kL, &kN, &kN, &ldr, &ld, &one, work, &ld, alpha, &ldr);
    }
  } else {
    Trtri(work, n, ld);  // cannot fail after a successful factorisation
    Lauum(work, n, ld);  // lower triangle <- K^-1
    if (d > 0) {
      g_symm(&kR, &kL, &ldr, &ld, &one, work, &ld, const_cast<double*>(r), &ldr, &zero,
             alpha, &ldr);  // alpha^T = R^T K^-1
    }
  }
  double quad = 0.0;
  for (int64_t i = 0; i < nd; ++i) quad += r[i] * alpha[i];
  *value = 0.5 * d * logdet + 0.5 * quad + 0.5 * static_cast<double>(nd) * kLog2Pi;
  if (!std::isfinite(*value)) {  // NaN/inf in K or R: poison everything, not just a part
    *value = std::numeric_limits<double>::quiet_NaN();
    FillNaN(work, nn);
    FillNaN(alpha, nd);
    return;
  }
  if (!grad) return;
  if (d > 0) {
    double minus_one = -1.0, beta = static_cast<double>(d);
    // lower triangle <- D K^-1 - alpha alpha^T = 2G
    g_syrk(&kL, &kT, &ld, &ldr, &minus_one, alpha, &ldr, &beta, work, &ld);
  } else {  // D = 0: the gradient is zero
    for (int64_t j = 0; j < n; ++j) std::memset(work + j * n + j, 0, sizeof(double) * (n - j));
  }
  if (packed) return;
  for (int64_t j = 0; j < n; ++j) {
    double* col = work + j * n;               // column j (column-major) == row j (row-major)
    std::memset(col, 0, sizeof(double) * j);  // strictly upper (column-major) -> 0
    col[j] *= 0.5;                            // diagonal: 2 G_jj -> G_jj
  }
}

// One likelihood's buffers, checked: K [..., N, N], R [..., N, D] and their outputs.
struct GpJob {
  const double* k;
  const double* r;
  double* value;
  double* work;
  double* alpha;
  int64_t n, d, batch;
  bool packed = false;
};

ffi::Error MakeJob(ffi::Buffer<ffi::F64>& k, ffi::Buffer<ffi::F64>& r,
                   ffi::ResultBuffer<ffi::F64>& value, ffi::ResultBuffer<ffi::F64>& work,
                   ffi::ResultBuffer<ffi::F64>& alpha, GpJob* job) {
  if (g_potrf == nullptr)
    return ffi::Error::Internal("jaxlrl gp_nll: BLAS/LAPACK pointers were never set");
  auto kd = k.dimensions();
  auto rd = r.dimensions();
  if (kd.size() < 2 || rd.size() != kd.size())
    return ffi::Error::InvalidArgument("jaxlrl gp_nll: expected K [..., N, N], R [..., N, D]");
  const int64_t n = kd[kd.size() - 1];
  const int64_t d = rd[rd.size() - 1];
  if (kd[kd.size() - 2] != n || rd[rd.size() - 2] != n)
    return ffi::Error::InvalidArgument("jaxlrl gp_nll: K must be square with R's rows");
  if (n > (int64_t{1} << 30) || d > (int64_t{1} << 30))
    return ffi::Error::InvalidArgument("jaxlrl gp_nll: too large for 32-bit LAPACK");
  const int64_t nn = n * n;
  *job = GpJob{k.typed_data(), r.typed_data(), value->typed_data(), work->typed_data(),
               alpha->typed_data(), n, d,
               nn == 0 ? 0 : static_cast<int64_t>(k.element_count()) / nn};
  return ffi::Error::Success();
}

void RunJob(const GpJob& job, bool grad) {
  const int64_t nn = job.n * job.n, nd = job.n * job.d;
  for (int64_t b = 0; b < job.batch; ++b) {
    GpElement(job.k + b * nn, job.r + b * nd, job.value + b, job.work + b * nn,
              job.alpha + b * nd, static_cast<int>(job.n), static_cast<int>(job.d), grad,
              job.packed);
  }
}

ffi::Error GpImpl(ffi::Buffer<ffi::F64> k, ffi::Buffer<ffi::F64> r,
                  ffi::ResultBuffer<ffi::F64> value, ffi::ResultBuffer<ffi::F64> work,
                  ffi::ResultBuffer<ffi::F64> alpha, bool grad, bool packed = false) {
  GpJob job;
  ffi::Error err = MakeJob(k, r, value, work, alpha, &job);
  if (!err.success()) return err;
  job.packed = packed;
  RunJob(job, grad);
  return ffi::Error::Success();
}

ffi::Error GpPacked(ffi::Buffer<ffi::F64> k, ffi::Buffer<ffi::F64> r,
                    ffi::ResultBuffer<ffi::F64> value, ffi::ResultBuffer<ffi::F64> work,
                    ffi::ResultBuffer<ffi::F64> alpha) {
  return GpImpl(k, r, value, work, alpha, true, true);
}

// The RBF kernel's VJP from a packed buffer (GpElement with packed): column-major, 2G_rc in
// the lower triangle (r >= c), K_rc = K_cr in the strict upper one, K = v exp(-gamma/2
// |x_r - x_c|^2) + b + (diagonal terms). One pass over the pairs r > c, in 64 x 64 tiles
// (each tile of the strict upper triangle is first copied, along its rows, into a local
// transposed tile), the column blocks split in two fixed halves run on two threads and
// added in a fixed order (the same results with one thread), with
// h = 2G_rc (K_rc - b), the RBF part:
//   dx_r += h (x_r - x_c), dx_c -= h (x_r - x_c), then dx *= -gamma;
//   sums[0] = sum h + v sum_i G_ii                   (d/d log v)
//   sums[1] = -gamma/2 sum h |x_r - x_c|^2            (d/d log gamma)
//   sums[2] = sum_{r>c} 2G_rc + sum_i G_ii          (d/d b: the sum of G over all entries)
//   sums[3] = sum_i G_ii                             (d/d of a diagonal term)
// which are rbf_gram's VJP (kernels.py) of the symmetric G and the bias's and white
// term's, read off the triangular storage once instead of XLA's six N^2 passes.
constexpr int kTile = 64;
constexpr int kMaxQ = 16;
constexpr int kParts = 2;  // fixed partition of the tiles: results do not depend on threads

struct RbfSums {
  double sh = 0.0, shd = 0.0, sg = 0.0;
};

// The tiles of column blocks part, part + kParts, ...: accumulates into dx [n, q] and s.
template <int Q>
void RbfVjpPart(const double* buf, const double* x, double b, int64_t n, int64_t q_rt,
                int part, double* dx, RbfSums* s) {
  const int64_t q = Q > 0 ? Q : q_rt;
  alignas(64) double kt[kTile * kTile];  // kt[cc * kTile + rr] = K[c0 + cc, r0 + rr]
  double diff[kMaxQ];
  double sh = 0.0, shd = 0.0, sg = 0.0;
  for (int64_t c0 = static_cast<int64_t>(part) * kTile; c0 < n; c0 += kParts * kTile) {
    const int64_t c1 = std::min<int64_t>(c0 + kTile, n);
    for (int64_t r0 = c0; r0 < n; r0 += kTile) {
      const int64_t r1 = std::min<int64_t>(r0 + kTile, n);
      for (int64_t r = r0; r < r1; ++r) {  // the strict upper tile, read along its rows
        const double* row = buf + r * n;    // column r (column-major): K[c, r] for c < r
        for (int64_t c = c0; c < std::min(c1, r); ++c) kt[(c - c0) * kTile + (r - r0)] = row[c];
      }
      for (int64_t c = c0; c < c1; ++c) {
        const double* g2 = buf + c * n;  // column c: 2G_rc for r >= c
        const double* kc = kt + (c - c0) * kTile - r0;
        const double* xc = x + c * q;
        double* dxc = dx + c * q;
        double acc[kMaxQ] = {0.0};
        for (int64_t r = std::max(r0, c + 1); r < r1; ++r) {
          const double g = g2[r];
          const double h = g * (kc[r] - b);
          const double* xr = x + r * q;
          double* dxr = dx + r * q;
          double d2 = 0.0;
          for (int64_t i = 0; i < q; ++i) {
            diff[i] = xr[i] - xc[i];
            d2 += diff[i] * diff[i];
          }
          for (int64_t i = 0; i < q; ++i) {
            dxr[i] += h * diff[i];
            acc[i] += h * diff[i];
          }
          sh += h;
          shd += h * d2;
          sg += g;
        }
        for (int64_t i = 0; i < q; ++i) dxc[i] -= acc[i];
      }
    }
  }
  s->sh = sh;
  s->shd = shd;
  s->sg = sg;
}

template <int Q>
void RbfVjpParts(const double* buf, const double* x, double b, int64_t n, int64_t q,
                 double* dx0, double* dx1, RbfSums* s) {
  bool threaded = false;
  try {
    std::thread second([&] { RbfVjpPart<Q>(buf, x, b, n, q, 1, dx1, s + 1); });
    RbfVjpPart<Q>(buf, x, b, n, q, 0, dx0, s);
    second.join();
    threaded = true;
  } catch (const std::system_error&) {  // no thread to be had: one after the other
  }
  if (!threaded) {
    RbfVjpPart<Q>(buf, x, b, n, q, 0, dx0, s);
    RbfVjpPart<Q>(buf, x, b, n, q, 1, dx1, s + 1);
  }
}

void RbfVjpElement(const double* buf, const double* x, const double* hyp, double* dx,
                   double* sums, int64_t n, int64_t q) {
  const double v = hyp[0], gamma = hyp[1], b = hyp[2];
  double sd = 0.0;
  for (int64_t c = 0; c < n; ++c) sd += 0.5 * buf[c * n + c];  // sum G_ii
  std::vector<double> dx1(n * q, 0.0);
  std::memset(dx, 0, sizeof(double) * n * q);
  RbfSums s[kParts];
  if (q == 2)
    RbfVjpParts<2>(buf, x, b, n, q, dx, dx1.data(), s);
  else
    RbfVjpParts<0>(buf, x, b, n, q, dx, dx1.data(), s);
  for (int64_t i = 0; i < n * q; ++i) dx[i] = -gamma * (dx[i] + dx1[i]);
  sums[0] = (s[0].sh + s[1].sh) + v * sd;
  sums[1] = -0.5 * gamma * (s[0].shd + s[1].shd);
  sums[2] = (s[0].sg + s[1].sg) + sd;
  sums[3] = sd;
}

ffi::Error RbfVjp(ffi::Buffer<ffi::F64> buf, ffi::Buffer<ffi::F64> x, ffi::Buffer<ffi::F64> hyp,
                  ffi::ResultBuffer<ffi::F64> dx, ffi::ResultBuffer<ffi::F64> sums) {
  auto bd = buf.dimensions();
  auto xd = x.dimensions();
  if (bd.size() < 2 || xd.size() != bd.size())
    return ffi::Error::InvalidArgument("jaxlrl rbf_vjp: expected buf [..., N, N], x [..., N, Q]");
  const int64_t n = bd[bd.size() - 1], q = xd[xd.size() - 1];
  if (bd[bd.size() - 2] != n || xd[xd.size() - 2] != n || q > kMaxQ)
    return ffi::Error::InvalidArgument("jaxlrl rbf_vjp: buf must be N x N, x N x Q, Q <= 16");
  const int64_t nn = n * n;
  const int64_t batch = nn == 0 ? 0 : static_cast<int64_t>(buf.element_count()) / nn;
  if (static_cast<int64_t>(hyp.element_count()) != 3 * batch)
    return ffi::Error::InvalidArgument("jaxlrl rbf_vjp: hyp must be [..., 3]");
  for (int64_t e = 0; e < batch; ++e)
    RbfVjpElement(buf.typed_data() + e * nn, x.typed_data() + e * n * q,
                  hyp.typed_data() + 3 * e, dx->typed_data() + e * n * q,
                  sums->typed_data() + 4 * e, n, q);
  return ffi::Error::Success();
}

template <bool kGrad>
ffi::Error Gp(ffi::Buffer<ffi::F64> k, ffi::Buffer<ffi::F64> r,
              ffi::ResultBuffer<ffi::F64> value, ffi::ResultBuffer<ffi::F64> work,
              ffi::ResultBuffer<ffi::F64> alpha) {
  return GpImpl(k, r, value, work, alpha, kGrad);
}

// Two independent likelihoods (the GPDM's K_Y and K_X). With parallel != 0 the second runs
// on its own thread while the first runs on XLA's (with the BLAS thread count the host set:
// OpenBLAS's two-thread level-3 calls at N ~ 1200 reach only ~1.2x one thread, so two
// single-threaded factorisations side by side finish sooner than one after the other).
ffi::Error GpPairImpl(ffi::Buffer<ffi::F64> k1, ffi::Buffer<ffi::F64> r1,
                      ffi::Buffer<ffi::F64> k2, ffi::Buffer<ffi::F64> r2,
                      ffi::ResultBuffer<ffi::F64> v1, ffi::ResultBuffer<ffi::F64> w1,
                      ffi::ResultBuffer<ffi::F64> a1, ffi::ResultBuffer<ffi::F64> v2,
                      ffi::ResultBuffer<ffi::F64> w2, ffi::ResultBuffer<ffi::F64> a2,
                      int32_t parallel, bool grad) {
  GpJob job1, job2;
  ffi::Error err = MakeJob(k1, r1, v1, w1, a1, &job1);
  if (!err.success()) return err;
  err = MakeJob(k2, r2, v2, w2, a2, &job2);
  if (!err.success()) return err;
  if (parallel != 0) {
    try {
      std::thread second([&] { RunJob(job2, grad); });
      RunJob(job1, grad);
      second.join();
      return ffi::Error::Success();
    } catch (const std::system_error&) {  // no thread to be had: one after the other
    }
  }
  RunJob(job1, grad);
  RunJob(job2, grad);
  return ffi::Error::Success();
}

template <bool kGrad>
ffi::Error GpPair(ffi::Buffer<ffi::F64> k1, ffi::Buffer<ffi::F64> r1,
                  ffi::Buffer<ffi::F64> k2, ffi::Buffer<ffi::F64> r2,
                  ffi::ResultBuffer<ffi::F64> v1, ffi::ResultBuffer<ffi::F64> w1,
                  ffi::ResultBuffer<ffi::F64> a1, ffi::ResultBuffer<ffi::F64> v2,
                  ffi::ResultBuffer<ffi::F64> w2, ffi::ResultBuffer<ffi::F64> a2,
                  int32_t parallel) {
  return GpPairImpl(k1, r1, k2, r2, v1, w1, a1, v2, w2, a2, parallel, kGrad);
}

}  // namespace

// Pointers to SciPy's dpotrf, dtrtri, dlauum, dtrsm, dtrmm, dsyrk, dsymm. Returns 0 on
// success, 1 if a routine is null.
extern "C" int jaxlrl_set_blas(void* potrf, void* trtri, void* lauum, void* trsm,
                               void* trmm, void* syrk, void* symm) {
  if (!potrf || !trtri || !lauum || !trsm || !trmm || !syrk || !symm) return 1;
  g_trtri = reinterpret_cast<trtri_t*>(trtri);
  g_lauum = reinterpret_cast<potrf_t*>(lauum);
  g_trsm = reinterpret_cast<trsm_t*>(trsm);
  g_trmm = reinterpret_cast<trsm_t*>(trmm);
  g_syrk = reinterpret_cast<syrk_t*>(syrk);
  g_symm = reinterpret_cast<symm_t*>(symm);
  g_potrf = reinterpret_cast<potrf_t*>(potrf);  // last: the handlers test this one
  return 0;
}

// The recursive routines on a column-major n x n array (lower triangle), for tests and the
// benchmark floor. Return LAPACK's info (lauum: always 0).
extern "C" int jaxlrl_potrf(double* a, int n) { return Potrf(a, n, n); }
extern "C" int jaxlrl_trtri(double* a, int n) { return Trtri(a, n, n); }
extern "C" int jaxlrl_lauum(double* a, int n) {
  Lauum(a, n, n);
  return 0;
}

namespace {

// K, R -> value, gradient (aliased to K), alpha.
auto SingleBinding() {
  return ffi::Ffi::Bind()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>();
}

// K1, R1, K2, R2 -> (value, gradient, alpha) for each; attribute parallel.
auto PairBinding() {
  return ffi::Ffi::Bind()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Attr<int32_t>("parallel");
}

// packed buffer, x, (v, gamma, b) -> dx, sums[4].
auto RbfVjpBinding() {
  return ffi::Ffi::Bind()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Arg<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>()
      .Ret<ffi::Buffer<ffi::F64>>();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_gp_value_grad_packed, GpPacked, SingleBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_rbf_vjp, RbfVjp, RbfVjpBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_gp_value_grad, Gp<true>, SingleBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_gp_value, Gp<false>, SingleBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_gp_pair_value_grad, GpPair<true>, PairBinding());
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxlrl_gp_pair_value, GpPair<false>, PairBinding());
