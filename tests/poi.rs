//! The O(n) Pole of Inaccessibility agrees with a brute force on small random maps.
use deadstick::terrain::poi::{Poi, pole_brute_force, pole_of_inaccessibility, poles_per_label};
use proptest::prelude::*;

proptest! {
    #[test]
    fn dp_matches_brute_force(w in 1usize..24, h in 1usize..24, seed in any::<u64>(), density in 0.3f64..0.95) {
        let mut x = seed | 1;
        let mut next = || { x ^= x << 13; x ^= x >> 7; x ^= x << 17; (x >> 11) as f64 / (1u64 << 53) as f64 };
        let mask: Vec<bool> = (0..w * h).map(|_| next() < density).collect();
        prop_assert_eq!(pole_of_inaccessibility(&mask, None, w, h), pole_brute_force(&mask, None, w, h));
        let labels: Vec<u32> = (0..w * h).map(|i| ((i % w) * 3 / w + (i / w) * 2 / h * 3) as u32).collect();
        prop_assert_eq!(
            pole_of_inaccessibility(&mask, Some(&labels), w, h),
            pole_brute_force(&mask, Some(&labels), w, h)
        );
        // Per label: the brute force over that label's cells alone.
        let per = poles_per_label(&mask, &labels, w, h);
        let mut want = Vec::new();
        for l in 0..6u32 {
            let m: Vec<bool> = mask.iter().zip(&labels).map(|(&m, &k)| m && k == l).collect();
            if let Some(p) = pole_brute_force(&m, Some(&labels), w, h) {
                want.push((l, p));
            }
        }
        prop_assert_eq!(per, want);
    }
}

#[test]
fn known_square_and_its_centre() {
    // 6 × 5 map with a 3 × 3 grass square at x 2..5, y 1..4.
    let (w, h) = (6, 5);
    let mut mask = vec![false; w * h];
    for y in 1..4 {
        for x in 2..5 {
            mask[y * w + x] = true;
        }
    }
    mask[0] = true;
    let p = pole_of_inaccessibility(&mask, None, w, h).expect("grass exists");
    assert_eq!(
        p,
        Poi {
            side: 3,
            x0: 2,
            y0: 1
        }
    );
    assert_eq!(p.centre_tiles(), (3.5, 2.5));
    assert_eq!(pole_of_inaccessibility(&[false; 4], None, 2, 2), None);
}

#[test]
fn labels_keep_the_square_inside_one_field() {
    // All grass, two fields split at x = 3: the largest one-field square is 3 wide.
    let (w, h) = (8, 8);
    let mask = vec![true; w * h];
    let labels: Vec<u32> = (0..w * h).map(|i| if i % w < 3 { 0 } else { 1 }).collect();
    assert_eq!(
        pole_of_inaccessibility(&mask, None, w, h).map(|p| p.side),
        Some(8)
    );
    let p = pole_of_inaccessibility(&mask, Some(&labels), w, h).expect("grass");
    assert_eq!(p.side, 5);
    assert!(p.x0 >= 3);
}
