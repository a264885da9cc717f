//! Bounded numeric flags and one-line command-line errors, shared by every binary.
//!
//! Every number a user types has a documented range, checked by clap before anything runs: a
//! flag declares `value_parser = within(LO, HI)` and states the same `[LO, HI]` in its help
//! (a test reads the help and checks the parser refuses just outside it). Bad flags end with
//! one line on stderr and exit 2, like every other bad input.

use std::ffi::OsStr;
use std::fmt::Display;
use std::str::FromStr;

use clap::builder::TypedValueParser;
use clap::error::ErrorKind;

/// A number of type `T` in the closed range `[lo, hi]` (finite, for floats).
#[derive(Debug, Clone, Copy)]
pub struct Within<T> {
    lo: T,
    hi: T,
}

/// The value parser of a flag whose value must lie in `[lo, hi]`.
pub const fn within<T>(lo: T, hi: T) -> Within<T> {
    Within { lo, hi }
}

/// What a bounded flag's type must offer: parsing, ordering, and (for floats) finiteness.
pub trait Bounded: FromStr + PartialOrd + Display + Copy + Send + Sync + 'static {
    fn is_finite_number(&self) -> bool;
}

impl Bounded for f64 {
    fn is_finite_number(&self) -> bool {
        self.is_finite()
    }
}

macro_rules! bounded_int {
    ($($t:ty),*) => {$(
        impl Bounded for $t {
            fn is_finite_number(&self) -> bool {
                true
            }
        }
    )*};
}
bounded_int!(u32, u64, usize, i32);

impl<T: Bounded> TypedValueParser for Within<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<T, clap::Error> {
        let name = arg
            .and_then(|a| a.get_long().map(|l| format!("--{l}")))
            .unwrap_or_else(|| "value".to_owned());
        let text = value.to_string_lossy();
        let invalid = |why: String| {
            clap::Error::raw(
                ErrorKind::ValueValidation,
                format!("{name} {text}: {why}\n"),
            )
            .with_cmd(cmd)
        };
        let v: T = text
            .trim()
            .parse()
            .map_err(|_| invalid(format!("not a number in [{}, {}]", self.lo, self.hi)))?;
        if !(v.is_finite_number() && v >= self.lo && v <= self.hi) {
            return Err(invalid(format!(
                "must be within [{}, {}]",
                self.lo, self.hi
            )));
        }
        Ok(v)
    }
}

/// The real-time settings of a loop process (`plant run`, `controller run`, `controller
/// excite`): both carry on when the host does not grant them.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RtArgs {
    /// Ask for SCHED_FIFO at this priority [1, 99] (carries on when not granted).
    #[arg(long, value_parser = within(1, 99))]
    pub rt_priority: Option<i32>,
    /// Lock memory with mlockall (carries on when not granted).
    #[arg(long)]
    pub mlock: bool,
}

/// The exit code of binary `bin`'s command: its own on success; an error is one line on
/// stderr with its causes (exit 2), as [`parse`] reports a bad flag.
pub fn exit_code(
    bin: &str,
    result: anyhow::Result<std::process::ExitCode>,
) -> std::process::ExitCode {
    result.unwrap_or_else(|e| {
        eprintln!("{bin}: error: {e:#}");
        std::process::ExitCode::from(2)
    })
}

/// Parses the command line of binary `bin`; help and version go to stdout (exit 0), an error
/// is one line on stderr naming the flag (exit 2).
pub fn parse<C: clap::Parser>(bin: &str) -> C {
    match C::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            // clap's first paragraph, joined (a missing-arguments error lists them below).
            let text = e.render().to_string();
            let first: Vec<&str> = text
                .trim_start()
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            let line = first.join(" ");
            let line = line.strip_prefix("error: ").unwrap_or(&line);
            eprintln!("{bin}: error: {line}");
            std::process::exit(2);
        }
    }
}

/// Declares a binary's command line and its `main`: each subcommand is listed once, with its
/// help, its arguments and the function that runs it, so the parser and the dispatch cannot
/// disagree. `main` parses with [`parse`] and ends through [`exit_code`]. A subcommand may carry
/// a `#[cfg(...)]` and then a `#[command(...)]` after its help.
///
/// ```ignore
/// plant::binary_main! {
///     name: "tool",
///     about: "What the tool does",
///     commands: {
///         /// Run it.
///         Run(tool::RunArgs) => tool::run,
///     }
/// }
/// ```
#[macro_export]
macro_rules! binary_main {
    (
        name: $name:literal,
        about: $about:literal,
        commands: {
            $(
                $(#[doc = $doc:literal])*
                $(#[cfg($cfg:meta)])?
                $(#[command($($command:tt)*)])?
                $variant:ident($args:ty) => $run:expr,
            )*
        }
    ) => {
        #[derive(clap::Parser)]
        #[command(name = $name, version, about = $about)]
        struct Cli {
            #[command(subcommand)]
            command: Cmd,
        }

        #[derive(clap::Subcommand)]
        #[allow(
            clippy::large_enum_variant,
            reason = "parsed once at start-up; a command's many flags are no cost"
        )]
        enum Cmd {
            $(
                $(#[doc = $doc])*
                $(#[cfg($cfg)])?
                $(#[command($($command)*)])?
                $variant($args),
            )*
        }

        fn main() -> std::process::ExitCode {
            let cli: Cli = $crate::runtime::flags::parse($name);
            let result = match cli.command {
                $(
                    $(#[cfg($cfg)])?
                    Cmd::$variant(args) => ($run)(args),
                )*
            };
            $crate::runtime::flags::exit_code($name, result)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Cli {
        /// A timeout [0.001, 10] s.
        #[arg(long, default_value_t = 1.0, value_parser = within(0.001, 10.0))]
        timeout: f64,
        /// A count [1, 5].
        #[arg(long, default_value_t = 1, value_parser = within(1u32, 5))]
        count: u32,
    }

    fn parse(args: &[&str]) -> Result<Cli, String> {
        Cli::try_parse_from(std::iter::once("t").chain(args.iter().copied()))
            .map_err(|e| e.to_string())
    }

    #[test]
    fn values_inside_the_range_are_taken() {
        let cli = parse(&["--timeout", "0.001", "--count=5"]).unwrap();
        assert_eq!((cli.timeout, cli.count), (0.001, 5));
        assert_eq!(parse(&[]).unwrap().timeout, 1.0);
    }

    #[test]
    fn values_outside_the_range_or_not_finite_are_refused_naming_the_flag() {
        for bad in ["nan", "inf", "-inf", "0", "10.001", "1e300", "-1", "x", ""] {
            let err = parse(&[&format!("--timeout={bad}")]).unwrap_err();
            assert!(
                err.contains("--timeout") && err.contains("[0.001, 10]"),
                "{bad}: {err}"
            );
        }
        for bad in ["0", "6", "-1", "99999999999999999999", "1.5"] {
            let err = parse(&[&format!("--count={bad}")]).unwrap_err();
            assert!(
                err.contains("--count") && err.contains("[1, 5]"),
                "{bad}: {err}"
            );
        }
    }
}
