//! `shearjam completions bash|zsh|fish|elvish|powershell` and `shearjam man`:
//! the shell completion script (`clap_complete`) and the man page in roff
//! (`clap_mangen`) of the command line it is given, printed on standard
//! output (a closed pipe is quiet, as for every command).

use anyhow::{Context, Result};

pub use clap_complete::Shell;

/// The completion script of `cmd` for `shell`, as text.
pub fn completions(shell: Shell, mut cmd: clap::Command) -> String {
    let mut out = Vec::new();
    let name = cmd.get_name().to_string();
    clap_complete::generate(shell, &mut cmd, name, &mut out);
    String::from_utf8_lossy(&out).into_owned()
}

/// The man page of `cmd` (section 1), roff.
pub fn man(cmd: clap::Command) -> Result<String> {
    let mut out = Vec::new();
    clap_mangen::Man::new(cmd)
        .render(&mut out)
        .context("cannot render the man page")?;
    Ok(String::from_utf8_lossy(&out).into_owned())
}

/// Prints `text` on standard output.
pub fn print(text: &str) -> Result<()> {
    Ok(crate::io::stdout::text(text)?)
}
