//! [`cli_names!`](crate::cli_names): one list of a fieldless enum's command-line names, from which
//! its `ALL`, `NAMES`, `name`, `Display` and `FromStr` follow, so rules and networks parse and
//! print alike and an unknown name's error lists the known ones.

/// Gives the fieldless enum `$ty` its command-line names: `cli_names!(Replan, "replan rule",
/// [Reached => "reached", Spent => "spent"])` adds `Replan::ALL` and `Replan::NAMES` (declaration
/// order), the `const fn name`, `Display` by name and `FromStr` from it, whose error reads
/// "unknown replan rule `x`; known: reached, spent".
#[macro_export]
macro_rules! cli_names {
    ($ty:ident, $what:literal, [$($variant:ident => $name:literal),+ $(,)?]) => {
        impl $ty {
            /// Every value, in declaration order.
            pub const ALL: [Self; [$($name),+].len()] = [$(Self::$variant),+];
            /// The command-line names, in declaration order.
            pub const NAMES: [&'static str; [$($name),+].len()] = [$($name),+];

            /// This value's command-line name.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name),+
                }
            }
        }

        impl ::std::fmt::Display for $ty {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::std::str::FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                Self::ALL
                    .into_iter()
                    .find(|v| v.name() == s)
                    .ok_or_else(|| format!(concat!("unknown ", $what, " `{}`; known: {}"), s, Self::NAMES.join(", ")))
            }
        }
    };
}

#[cfg(test)]
mod tests {
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Colour {
        Red,
        DeepBlue,
    }

    crate::cli_names!(Colour, "colour", [Red => "red", DeepBlue => "deep-blue"]);

    #[test]
    fn names_parse_back_and_unknown_names_list_the_known() {
        assert_eq!(Colour::ALL, [Colour::Red, Colour::DeepBlue]);
        assert_eq!(Colour::NAMES.map(|n| n.parse::<Colour>()), [Ok(Colour::Red), Ok(Colour::DeepBlue)]);
        assert_eq!(Colour::DeepBlue.to_string(), "deep-blue");
        assert_eq!("blue".parse::<Colour>(), Err("unknown colour `blue`; known: red, deep-blue".to_string()));
    }
}
