//! Text to [`Expr`]: pest parses the grammar (`grammar.pest`), its Pratt
//! parser applies the precedence, and names are resolved here, once, when
//! the experiment loads. Every error carries the byte offset it points at,
//! so the message can give the column and a caret.

use std::collections::BTreeMap;

use pest::Parser;
use pest::iterators::{Pair, Pairs};
use pest::pratt_parser::{Assoc, Op, PrattParser};

use super::expr::{Binary, Expr, Function, Symbol};

#[derive(pest_derive::Parser)]
#[grammar = "problem/plant/expression/grammar.pest"]
struct Grammar;

/// The names an expression may use.
#[derive(Debug, Clone, Copy)]
pub struct Scope<'a> {
    /// State names, in order.
    pub states: &'a [String],
    /// Control names.
    pub controls: &'a [String],
    /// Disturbance names.
    pub disturbances: &'a [String],
    /// Named constants.
    pub parameters: &'a BTreeMap<String, f64>,
    /// Named formulas already parsed (a use is the formula itself).
    pub definitions: &'a BTreeMap<String, Expr>,
    /// Whether disturbances may appear: not in the cost, whose
    /// `-gamma^2 |w|^2` is the game's and added by tpi.
    pub disturbances_allowed: bool,
}

/// What is wrong with an expression, and where (a byte offset into it).
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    /// Byte offset of the fault.
    pub offset: usize,
    /// What is wrong, and what is expected.
    pub message: String,
}

impl ParseError {
    fn at(offset: usize, message: impl Into<String>) -> Self {
        Self {
            offset,
            message: message.into(),
        }
    }

    /// `column C: message`, then the text with a caret under the fault.
    pub fn describe(&self, text: &str) -> String {
        let offset = self.offset.min(text.len());
        let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
        let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
        let column = text[line_start..offset].chars().count() + 1;
        let line = text[..offset].matches('\n').count() + 1;
        let at = if text.contains('\n') {
            format!("line {line}, column {column}")
        } else {
            format!("column {column}")
        };
        format!(
            "{at}: {}\n    {}\n    {}^",
            self.message,
            &text[line_start..line_end],
            " ".repeat(column - 1)
        )
    }
}

/// A parsed piece with the bytes it spans.
struct Spanned {
    expr: Expr,
    start: usize,
    end: usize,
}

/// Parse `text` in `scope`: an expression with its constant parts folded.
pub fn parse(text: &str, scope: &Scope) -> Result<Expr, ParseError> {
    if text.trim().is_empty() {
        return Err(ParseError::at(
            0,
            "expected an expression, got an empty string",
        ));
    }
    parentheses(text)?;
    let mut pairs = Grammar::parse(Rule::formula, text).map_err(syntax_error)?;
    let expr = pairs.next().expect("a formula holds one expression");
    Ok(expression(expr.into_inner(), text, scope)?.expr)
}

/// The names `text` uses (signals, parameters, definitions, functions), in
/// order, from pest's tokens: what a definition depends on, before any of
/// them is parsed.
pub fn names_in(text: &str) -> Result<Vec<String>, ParseError> {
    if text.trim().is_empty() {
        return Err(ParseError::at(
            0,
            "expected an expression, got an empty string",
        ));
    }
    parentheses(text)?;
    let pairs = Grammar::parse(Rule::formula, text).map_err(syntax_error)?;
    Ok(pairs
        .flatten()
        .filter(|p| p.as_rule() == Rule::name)
        .map(|p| p.as_str().to_string())
        .collect())
}

/// One `expr` pair's contents, with precedence.
fn expression(pairs: Pairs<Rule>, text: &str, scope: &Scope) -> Result<Spanned, ParseError> {
    PrattParser::new()
        .op(Op::infix(Rule::add, Assoc::Left) | Op::infix(Rule::sub, Assoc::Left))
        .op(Op::infix(Rule::mul, Assoc::Left) | Op::infix(Rule::div, Assoc::Left))
        .op(Op::prefix(Rule::neg))
        .op(Op::infix(Rule::pow, Assoc::Right))
        .map_primary(|pair| primary(pair, text, scope))
        .map_prefix(|op, operand| {
            let operand = operand?;
            finite(
                Expr::neg(operand.expr),
                op.as_span().start(),
                operand.end,
                text,
            )
        })
        .map_infix(|lhs, op, rhs| {
            let (lhs, rhs) = (lhs?, rhs?);
            let op = match op.as_rule() {
                Rule::add => Binary::Add,
                Rule::sub => Binary::Sub,
                Rule::mul => Binary::Mul,
                Rule::div => Binary::Div,
                _ => Binary::Pow,
            };
            if let (Binary::Pow, Expr::Number(base), false) =
                (op, &lhs.expr, matches!(rhs.expr, Expr::Number(_)))
                && *base <= 0.0
            {
                return Err(ParseError::at(
                    lhs.start,
                    format!("`{base}` raised to a varying power is not defined; expected a positive base"),
                ));
            }
            finite(Expr::binary(op, lhs.expr, rhs.expr), lhs.start, rhs.end, text)
        })
        .parse(pairs)
}

/// A constant that folded to infinity or NaN is an error at its text.
fn finite(expr: Expr, start: usize, end: usize, text: &str) -> Result<Spanned, ParseError> {
    if let Expr::Number(v) = expr
        && !v.is_finite()
    {
        return Err(ParseError::at(
            start,
            format!(
                "the constant `{}` is {v}; expected a finite number",
                text[start..end].trim()
            ),
        ));
    }
    Ok(Spanned { expr, start, end })
}

/// A number, a name, a call or a parenthesised expression.
fn primary(pair: Pair<Rule>, text: &str, scope: &Scope) -> Result<Spanned, ParseError> {
    let (start, end) = (pair.as_span().start(), pair.as_span().end());
    match pair.as_rule() {
        Rule::number => {
            let value: f64 = pair.as_str().parse().expect("the grammar's numbers parse");
            finite(Expr::Number(value), start, end, text)
        }
        Rule::name => finite(resolve(pair.as_str(), start, scope)?, start, end, text),
        Rule::call => {
            let mut inner = pair.into_inner();
            let name = inner.next().expect("a call starts with its name");
            let args = inner
                .map(|arg| expression(arg.into_inner(), text, scope).map(|a| a.expr))
                .collect::<Result<Vec<_>, _>>()?;
            let f = function(name.as_str(), start, args.len())?;
            finite(Expr::call(f, args), start, end, text)
        }
        _ => {
            let inner = expression(pair.into_inner(), text, scope)?;
            Ok(Spanned {
                start,
                end,
                ..inner
            })
        }
    }
}

/// The function called `name` with `given` arguments.
fn function(name: &str, offset: usize, given: usize) -> Result<Function, ParseError> {
    let Some((f, arity)) = Function::named(name) else {
        return Err(ParseError::at(
            offset,
            format!(
                "unknown function `{name}`; expected one of {}",
                Function::ALL.map(|(_, n, _)| n).join(", ")
            ),
        ));
    };
    if given != arity {
        let s = if arity == 1 { "" } else { "s" };
        return Err(ParseError::at(
            offset,
            format!("`{name}` takes {arity} argument{s}, got {given}"),
        ));
    }
    Ok(f)
}

/// A name: a signal, a parameter's value, or `pi`.
fn resolve(name: &str, offset: usize, scope: &Scope) -> Result<Expr, ParseError> {
    let find = |names: &[String]| names.iter().position(|n| n == name);
    if let Some(i) = find(scope.states) {
        return Ok(Expr::Symbol(Symbol::State(i)));
    }
    if let Some(i) = find(scope.controls) {
        return Ok(Expr::Symbol(Symbol::Control(i)));
    }
    if let Some(i) = find(scope.disturbances) {
        return if scope.disturbances_allowed {
            Ok(Expr::Symbol(Symbol::Disturbance(i)))
        } else {
            Err(ParseError::at(
                offset,
                format!(
                    "the cost may not use the disturbance `{name}`: tpi adds the game's `- gamma^2 |w|^2` itself"
                ),
            ))
        };
    }
    if let Some(value) = scope.parameters.get(name) {
        return Ok(Expr::Number(*value));
    }
    if let Some(formula) = scope.definitions.get(name) {
        if !scope.disturbances_allowed && formula.reads_disturbance() {
            return Err(ParseError::at(
                offset,
                format!(
                    "the cost may not use `{name}`: it reads a disturbance, and tpi adds the game's `- gamma^2 |w|^2` itself"
                ),
            ));
        }
        return Ok(formula.clone());
    }
    if name == "pi" {
        return Ok(Expr::Number(std::f64::consts::PI));
    }
    if Function::named(name).is_some() {
        return Err(ParseError::at(
            offset,
            format!("`{name}` is a function: call it as `{name}(...)`"),
        ));
    }
    let list = |what: &str, names: &[String]| {
        (!names.is_empty()).then(|| format!("{what} {}", names.join(", ")))
    };
    let parameters: Vec<String> = scope.parameters.keys().cloned().collect();
    let definitions: Vec<String> = scope.definitions.keys().cloned().collect();
    let known: Vec<String> = [
        list("states", scope.states),
        list("controls", scope.controls),
        list("disturbances", scope.disturbances).filter(|_| scope.disturbances_allowed),
        list("parameters", &parameters),
        list("definitions", &definitions),
    ]
    .into_iter()
    .flatten()
    .chain(["pi".to_string()])
    .collect();
    Err(ParseError::at(
        offset,
        format!(
            "unknown name `{name}`; expected one of: {}",
            known.join("; ")
        ),
    ))
}

/// Parentheses that do not pair, pointed at (pest would only see the end).
fn parentheses(text: &str) -> Result<(), ParseError> {
    let mut open = Vec::new();
    for (i, c) in text.char_indices() {
        match c {
            '(' => open.push(i),
            ')' if open.pop().is_none() => {
                return Err(ParseError::at(
                    i,
                    "syntax error: `)` without a `(` before it",
                ));
            }
            _ => {}
        }
    }
    match open.pop() {
        Some(i) => Err(ParseError::at(i, "syntax error: this `(` is never closed")),
        None => Ok(()),
    }
}

/// pest's syntax error in words.
fn syntax_error(e: pest::error::Error<Rule>) -> ParseError {
    let offset = match e.location {
        pest::error::InputLocation::Pos(p) => p,
        pest::error::InputLocation::Span((s, _)) => s,
    };
    let expected = match &e.variant {
        pest::error::ErrorVariant::ParsingError { positives, .. } => {
            let mut words: Vec<&str> = positives.iter().map(|r| describe_rule(*r)).collect();
            words.dedup();
            words.join(" or ")
        }
        pest::error::ErrorVariant::CustomError { message } => message.clone(),
    };
    ParseError::at(offset, format!("syntax error: expected {expected}"))
}

/// A grammar rule as the user knows it.
fn describe_rule(rule: Rule) -> &'static str {
    match rule {
        Rule::add | Rule::sub | Rule::mul | Rule::div | Rule::pow => "an operator",
        Rule::EOI => "the end of the expression",
        _ => "a number, a name, `-` or `(`",
    }
}

/// `text` parsed over states `x`, `y`, control `u`, disturbance `w` and
/// the constants `parameters`: the scope the expression tests share.
#[cfg(test)]
pub(super) fn parse_xy(text: &str, parameters: &BTreeMap<String, f64>) -> Expr {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let (states, controls, disturbances) = (names(&["x", "y"]), names(&["u"]), names(&["w"]));
    let definitions = BTreeMap::new();
    let scope = Scope {
        states: &states,
        controls: &controls,
        disturbances: &disturbances,
        parameters,
        definitions: &definitions,
        disturbances_allowed: true,
    };
    parse(text, &scope).unwrap_or_else(|e| panic!("{text}: {e:?}"))
}
