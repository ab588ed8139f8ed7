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
