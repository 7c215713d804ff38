//! `V = c q (1 + s)` with a softplus `s`: `V >= c q`, and `V = 1.69 c q`
//! at zero initialisation (`1 + softplus(0)`). The softplus is flat
//! towards its floor `V = c q`, where the network stops learning
//! (docs/design.md, "The Riccati value prior").

use super::{Algebra, Constants, Form, Slope};
use crate::approximator::Head;

/// The one-plus form.
pub struct OnePlus;

impl Form for OnePlus {
    const NAME: &'static str = "one-plus";
    const HEAD: Head = Head::Softplus;
    const EVALUATION: &'static str =
        "V = scale * q * (1 + s), q = (x - state) @ P @ (x - state), s the network's output y";

    fn level<A: Algebra>(a: &mut A, s: &A::Rows, k: Constants) -> (A::Rows, Slope<A::Rows>) {
        let scaled = a.scaled(s, k.scale);
        (a.shifted(&scaled, k.scale), Slope::Constant(k.scale))
    }
}
