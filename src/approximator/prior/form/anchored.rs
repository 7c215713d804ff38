//! `V = q exp(z(x) - z(x_e))` with a linear head (`kind = "anchored"`):
//! the Hessian at `x_e` is `2 P` whatever the weights (docs/design.md,
//! "The anchored value"), so the
//! greedy law of `V` is the Riccati controller there; `V = q` at zero
//! initialisation. No scale: one would multiply the local gain. Its
//! level is the exp form's, of the anchored output.

use super::exp::Exp;
use super::{Algebra, Constants, Form, Slope};
use crate::approximator::Head;

/// The anchored form.
pub struct Anchored;

impl Form for Anchored {
    const NAME: &'static str = "anchored";
    const HEAD: Head = Head::Linear;
    const ANCHORED: bool = true;
    const EVALUATION: &'static str = "V = q * exp(s - s0), q = (x - state) @ P @ (x - state), s the network's output y, s0 its output at x = state";

    fn level<A: Algebra>(a: &mut A, s: &A::Rows, k: Constants) -> (A::Rows, Slope<A::Rows>) {
        Exp::level(a, s, k)
    }
}
