//! `V = q (f + c s)` with a softplus `s`, started at `V = c q` by the
//! output bias (`c softplus(shift) = c - f`) and never below `f q`: the
//! floor moved down from the one-plus form's `c q`.

use super::{Algebra, Constants, Form, Slope};
use crate::approximator::Head;

/// The unit form.
pub struct Unit;

impl Form for Unit {
    const NAME: &'static str = "unit";
    const HEAD: Head = Head::Softplus;
    const FLOOR: bool = true;
    const EVALUATION: &'static str =
        "V = q * (floor + scale * s), q = (x - state) @ P @ (x - state), s the network's output y";

    fn level<A: Algebra>(a: &mut A, s: &A::Rows, k: Constants) -> (A::Rows, Slope<A::Rows>) {
        let scaled = a.scaled(s, k.scale);
        (a.shifted(&scaled, k.floor), Slope::Constant(k.scale))
    }

    fn shift(k: Constants) -> f64 {
        (1.0 - k.floor / k.scale).exp_m1().ln()
    }
}
