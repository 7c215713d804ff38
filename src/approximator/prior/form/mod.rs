//! The forms of the value prior `V = q g(s)`: how the network's output `s`
//! sets the level over the quadratic `q` (docs/design.md, "The Riccati
//! value prior"). Each form is one file: its level `g(s)` and slope
//! `g'(s)` written once over an [`Algebra`] (burn's tensors when training,
//! the ONNX graph when exporting), the head it needs, the output bias that
//! starts it at `V = c q`, and the formula an export states. A new form is
//! a file here, a variant of [`PriorForm`] and a line of [`on_form!`].

mod anchored;
mod exp;
mod one_plus;
mod unit;

use serde::{Deserialize, Serialize};

use crate::approximator::Head;

/// What a form's level is computed on: rows of `s`, scaled, shifted and
/// exponentiated.
pub trait Algebra {
    /// A column of rows.
    type Rows: Clone;
    /// `c a`.
    fn scaled(&mut self, a: &Self::Rows, c: f64) -> Self::Rows;
    /// `a + c`.
    fn shifted(&mut self, a: &Self::Rows, c: f64) -> Self::Rows;
    /// `exp(a)`.
    fn exp(&mut self, a: &Self::Rows) -> Self::Rows;
}

/// `g'(s)`: a constant, or one per row.
pub enum Slope<R> {
    /// The same for every row.
    Constant(f64),
    /// Row by row.
    Rows(R),
}

/// The constants a level reads: the scale `c` and the floor `f`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constants {
    /// `c`.
    pub scale: f64,
    /// `f` (the `unit` form's; 0 for the others).
    pub floor: f64,
}

/// A form of the prior.
pub trait Form {
    /// The name as written in the file and in an export.
    const NAME: &'static str;
    /// The head its network must have.
    const HEAD: Head;
    /// Whether `s` is read as `z(x) - z(x_e)` (the network's output at the
    /// operating point subtracted).
    const ANCHORED: bool = false;
    /// Whether the file may set `floor`.
    const FLOOR: bool = false;
    /// The export's statement of `V` (`q`, `s`, `scale` and `floor` as its
    /// metadata names them).
    const EVALUATION: &'static str;
    /// `g(s)` and `g'(s)`.
    fn level<A: Algebra>(a: &mut A, s: &A::Rows, k: Constants) -> (A::Rows, Slope<A::Rows>);
    /// The shift of the output bias at initialisation that makes `V = c q`
    /// (or the form's own starting level) with zero last-layer weights.
    fn shift(_: Constants) -> f64 {
        0.0
    }
}

/// How the value network scales the prior's quadratic `q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PriorForm {
    /// `V = c q (1 + s)`, softplus `s`: [`one_plus`].
    OnePlus,
    /// `V = q (f + c s)`, softplus `s`: [`unit`]. The default: with floor
    /// 0 it can go below `c q` wherever the cost does.
    #[default]
    Unit,
    /// `V = c q exp(s)`, linear `s`: [`exp`].
    Exp,
    /// `V = q exp(z(x) - z(x_e))` (`kind = "anchored"`, not a `form` of its
    /// own): [`anchored`].
    #[serde(skip)]
    Anchored,
}

/// `$body` with `$f` the type of `$form`'s [`Form`].
macro_rules! on_form {
    ($form:expr, $f:ident => $body:expr) => {
        match $form {
            PriorForm::OnePlus => {
                type $f = one_plus::OnePlus;
                $body
            }
            PriorForm::Unit => {
                type $f = unit::Unit;
                $body
            }
            PriorForm::Exp => {
                type $f = exp::Exp;
                $body
            }
            PriorForm::Anchored => {
                type $f = anchored::Anchored;
                $body
            }
        }
    };
}

impl PriorForm {
    /// Every form.
    pub const ALL: [PriorForm; 4] = [
        PriorForm::OnePlus,
        PriorForm::Unit,
        PriorForm::Exp,
        PriorForm::Anchored,
    ];

    /// The form named `name` (as [`PriorForm::name`] writes it).
    pub fn named(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|form| form.name() == name)
    }

    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        on_form!(self, F => F::NAME)
    }

    /// The head the network must have under this form.
    pub fn head(self) -> Head {
        on_form!(self, F => F::HEAD)
    }

    /// Whether the network's output is read relative to its value at `x_e`.
    pub fn anchored(self) -> bool {
        on_form!(self, F => F::ANCHORED)
    }

    /// Whether the form has a `floor` setting.
    pub fn takes_floor(self) -> bool {
        on_form!(self, F => F::FLOOR)
    }

    /// The export's statement of `V`.
    pub fn evaluation(self) -> &'static str {
        on_form!(self, F => F::EVALUATION)
    }

    /// The shift of the network's output bias at initialisation, for the
    /// scale `c` and floor `f`.
    pub fn shift(self, scale: f64, floor: f64) -> f64 {
        on_form!(self, F => F::shift(Constants { scale, floor }))
    }

    /// `g(s)` and `g'(s)` on `a`.
    pub fn level<A: Algebra>(
        self,
        a: &mut A,
        s: &A::Rows,
        k: Constants,
    ) -> (A::Rows, Slope<A::Rows>) {
        on_form!(self, F => F::level(a, s, k))
    }
}
