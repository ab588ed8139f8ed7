//! Property tests: the operator against the dense definition (IV.1) and the adjoint identity.

use milc_core::{BlockToeplitz, Method};
use proptest::prelude::*;

fn dense_definition(
    markov: &[f64],
    ny: usize,
    nu: usize,
    len: usize,
    n: usize,
    start: i64,
) -> Vec<f64> {
    // J[i n + t, j n + s] = h_ij(t - s) with h_ij(start + k) = markov[i, j, k]
    let mut d = vec![0.0; ny * n * nu * n];
    for i in 0..ny {
        for j in 0..nu {
            for t in 0..n {
                for s in 0..n {
                    let k = t as i64 - s as i64 - start;
                    if (0..len as i64).contains(&k) {
                        d[(i * n + t) * (nu * n) + j * n + s] =
                            markov[(i * nu + j) * len + k as usize];
                    }
                }
            }
        }
    }
    d
}

/// (ny, nu, L, n, start, markov, u, e, use_fft)
type Case = (
    usize,
    usize,
    usize,
    usize,
    i64,
    Vec<f64>,
    Vec<f64>,
    Vec<f64>,
    bool,
);

fn case() -> impl Strategy<Value = Case> {
    (
        1usize..4,
        1usize..4,
        1usize..40,
        1usize..50,
        -60i64..20,
        any::<bool>(),
    )
        .prop_flat_map(|(ny, nu, len, n, start, sparse)| {
            let coef = if sparse {
                prop_oneof![3 => Just(0.0), 1 => -10.0..10.0f64].boxed()
            } else {
                (-10.0..10.0f64).boxed()
            };
            (
                Just(ny),
                Just(nu),
                Just(len),
                Just(n),
                Just(start),
                proptest::collection::vec(coef, ny * nu * len),
                proptest::collection::vec(-1.0..1.0f64, nu * n),
                proptest::collection::vec(-1.0..1.0f64, ny * n),
                any::<bool>(),
            )
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn products_match_the_dense_definition((ny, nu, len, n, start, markov, u, e, fft) in case()) {
        let method = if fft { Method::Fft } else { Method::Direct };
        let op = BlockToeplitz::new(markov.clone(), ny, nu, len, n, start, method).unwrap();
        let d = dense_definition(&markov, ny, nu, len, n, start);
        prop_assert_eq!(&op.to_dense(), &d);
        let y = op.apply(&u).unwrap();
        let x = op.apply_transpose(&e).unwrap();
        let cols = nu * n;
        let scale = markov.iter().fold(1.0f64, |a, v| a.max(v.abs())) * (len as f64);
        for r in 0..ny * n {
            let yr: f64 = (0..cols).map(|c| d[r * cols + c] * u[c]).sum();
            prop_assert!((y[r] - yr).abs() <= 1e-12 * scale, "J·u row {}: {} vs {}", r, y[r], yr);
        }
        for c in 0..cols {
            let xr: f64 = (0..ny * n).map(|r| d[r * cols + c] * e[r]).sum();
            prop_assert!((x[c] - xr).abs() <= 1e-12 * scale, "Jᵀ·e col {}: {} vs {}", c, x[c], xr);
        }
    }

    #[test]
    fn adjoint_identity((ny, nu, len, n, start, markov, u, e, fft) in case()) {
        let method = if fft { Method::Fft } else { Method::Direct };
        let op = BlockToeplitz::new(markov, ny, nu, len, n, start, method).unwrap();
        let ju = op.apply(&u).unwrap();
        let jte = op.apply_transpose(&e).unwrap();
        let lhs: f64 = ju.iter().zip(&e).map(|(a, b)| a * b).sum();
        let rhs: f64 = u.iter().zip(&jte).map(|(a, b)| a * b).sum();
        let scale = 1.0 + ju.iter().map(|v| v.abs()).sum::<f64>() + jte.iter().map(|v| v.abs()).sum::<f64>();
        prop_assert!((lhs - rhs).abs() <= 1e-12 * scale, "<Ju,e> = {} but <u,Jᵀe> = {}", lhs, rhs);
    }

    #[test]
    fn engines_agree_and_block_diagonal_is_the_diagonal((ny, nu, len, n, start, markov, u, _e, _f) in case()) {
        let fft = BlockToeplitz::new(markov.clone(), ny, nu, len, n, start, Method::Fft).unwrap();
        let direct = fft.with_method(Method::Direct).unwrap();
        let a = fft.apply(&u).unwrap();
        let b = direct.apply(&u).unwrap();
        for (p, q) in a.iter().zip(&b) {
            prop_assert!((p - q).abs() <= 1e-11 * (1.0 + q.abs()));
        }
        let bd = fft.block_diagonal();
        let mut m2 = markov.clone();
        for i in 0..ny { for j in 0..nu { if i != j { m2[(i*nu+j)*len..(i*nu+j+1)*len].fill(0.0); } } }
        prop_assert_eq!(bd.markov(), &m2[..]);
        prop_assert_eq!(bd.to_dense(), dense_definition(&m2, ny, nu, len, n, start));
        let c = bd.apply(&u).unwrap();
        let d = BlockToeplitz::new(m2, ny, nu, len, n, start, Method::Direct).unwrap().apply(&u).unwrap();
        for (p, q) in c.iter().zip(&d) {
            prop_assert!((p - q).abs() <= 1e-11 * (1.0 + q.abs()));
        }
    }
}

/// `D·x` (or `Dᵀ·x`) of a dense row-major `rows × cols` matrix.
fn dense_mul(d: &[f64], rows: usize, cols: usize, x: &[f64], transpose: bool) -> Vec<f64> {
    if transpose {
        let mut y = vec![0.0; cols];
        for r in 0..rows {
            for c in 0..cols {
                y[c] += d[r * cols + c] * x[r];
            }
        }
        y
    } else {
        (0..rows)
            .map(|r| (0..cols).map(|c| d[r * cols + c] * x[c]).sum())
            .collect()
    }
}

#[test]
fn engines_match_reference_including_out_of_range_lags() {
    let (ny, nu, len, n) = (2, 3, 11, 7);
    for start in [-12i64, -5, 0, 3, 9] {
        let markov: Vec<f64> = (0..ny * nu * len)
            .map(|q| ((q * 37 % 17) as f64 - 8.0) / 3.0)
            .collect();
        let reference = dense_definition(&markov, ny, nu, len, n, start);
        for method in [Method::Fft, Method::Direct, Method::Auto] {
            let op = BlockToeplitz::new(markov.clone(), ny, nu, len, n, start, method).unwrap();
            assert_eq!(op.to_dense(), reference, "start {start}");
            let u: Vec<f64> = (0..nu * n).map(|q| (q as f64 * 0.7).sin()).collect();
            let e: Vec<f64> = (0..ny * n).map(|q| (q as f64 * 1.3).cos()).collect();
            let y = op.apply(&u).unwrap();
            let x = op.apply_transpose(&e).unwrap();
            let yr = dense_mul(&reference, ny * n, nu * n, &u, false);
            let xr = dense_mul(&reference, ny * n, nu * n, &e, true);
            for (a, b) in y.iter().zip(&yr).chain(x.iter().zip(&xr)) {
                assert!(
                    (a - b).abs() < 1e-12,
                    "{method:?} start {start}: {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn all_zero_input_channels_are_skipped_correctly() {
    let (ny, nu, len, n) = (3, 3, 9, 12);
    let markov: Vec<f64> = (0..ny * nu * len)
        .map(|q| ((q * 13 % 11) as f64) - 5.0)
        .collect();
    let reference = dense_definition(&markov, ny, nu, len, n, -4);
    let op = BlockToeplitz::new(markov, ny, nu, len, n, -4, Method::Fft).unwrap();
    for zero in 0..nu {
        let mut u: Vec<f64> = (0..nu * n).map(|q| (q as f64 * 0.3).cos()).collect();
        u[zero * n..(zero + 1) * n].fill(0.0);
        let y = op.apply(&u).unwrap();
        let yr = dense_mul(&reference, ny * n, nu * n, &u, false);
        for (a, b) in y.iter().zip(&yr) {
            assert!((a - b).abs() < 1e-12);
        }
    }
    assert!(op
        .apply(&vec![0.0; nu * n])
        .unwrap()
        .iter()
        .all(|&v| v == 0.0));
}
