//! `V = c q exp(s)` with a linear `s`: `V = c q` at zero initialisation,
//! and the level moves both ways at the same rate, with no floor.

use super::{Algebra, Constants, Form, Slope};
use crate::approximator::Head;

/// The exp form.
pub struct Exp;

impl Form for Exp {
    const NAME: &'static str = "exp";
    const HEAD: Head = Head::Linear;
    const EVALUATION: &'static str =
        "V = scale * q * exp(s), q = (x - state) @ P @ (x - state), s the network's output y";

    fn level<A: Algebra>(a: &mut A, s: &A::Rows, k: Constants) -> (A::Rows, Slope<A::Rows>) {
        let e = a.exp(s);
        let g = a.scaled(&e, k.scale);
        (g.clone(), Slope::Rows(g))
    }
}
