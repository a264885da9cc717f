//! Two network namespaces joined by a veth pair, standing for two hosts on one wire: made with
//! `ip`, and removed when dropped (every exit path of the benchmark, errors and signals
//! included, since the benchmark turns SIGINT into a stop flag and unwinds).
//!
//! Traffic stays inside them: the pair's ends live only in the two namespaces, on a private
//! /30, with no route out. The namespaces share the file system, /dev/shm included, so each
//! side's processes still need an iceoryx2 namespace of their own.

use std::process::Command;

use anyhow::{Context, bail};

use crate::harness::namespace::{base36, nanos_now};

/// The address of host A's end (the plant's side) and host B's end, on a /30 of their own.
pub const HOST_A: &str = "10.213.0.1";
pub const HOST_B: &str = "10.213.0.2";

/// One end of the pair: its namespace and interface.
#[derive(Debug, Clone)]
pub struct End {
    pub netns: String,
    pub device: String,
}

impl End {
    /// `cmd` run inside this namespace (`ip netns exec`), its arguments and environment kept.
    pub fn wrap(&self, cmd: &Command) -> Command {
        let mut wrapped = Command::new("ip");
        wrapped.args(["netns", "exec", &self.netns]);
        wrapped.arg(cmd.get_program());
        wrapped.args(cmd.get_args());
        for (key, value) in cmd.get_envs() {
            match value {
                Some(v) => wrapped.env(key, v),
                None => wrapped.env_remove(key),
            };
        }
        if let Some(dir) = cmd.get_current_dir() {
            wrapped.current_dir(dir);
        }
        wrapped
    }

    /// Takes this end's interface down (`up` false) or brings it back.
    pub fn set_link(&self, up: bool) -> anyhow::Result<()> {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.netns, "link", "set", &self.device, state])
    }
}

/// The two namespaces and the pair between them; removed on drop.
#[derive(Debug)]
pub struct VethPair {
    pub a: End,
    pub b: End,
    made: Vec<String>,
}

/// Refuses to go on unless this process runs as root (namespaces and links need it).
pub fn require_root() -> anyhow::Result<()> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        bail!("bench bridge-bench makes network namespaces and a veth pair: run it as root (sudo)");
    }
    Ok(())
}

impl VethPair {
    /// Makes `dipA<unique>` and `dipB<unique>` joined by `dva<unique>` / `dvb<unique>`, both
    /// ends up with [`HOST_A`] and [`HOST_B`], loopback up in each. A step that fails removes
    /// what the earlier ones made.
    pub fn make() -> anyhow::Result<Self> {
        // Interface names have at most 15 bytes: "dva" and 8 base-36 digits.
        let unique = format!(
            "{:0>4}{:0>4}",
            base36(u64::from(std::process::id()) % 1_679_616),
            base36(nanos_now() % 1_679_616)
        );
        let a = End {
            netns: format!("dipA{unique}"),
            device: format!("dva{unique}"),
        };
        let b = End {
            netns: format!("dipB{unique}"),
            device: format!("dvb{unique}"),
        };
        let mut pair = Self {
            a,
            b,
            made: Vec::new(),
        };
        pair.build()?;
        Ok(pair)
    }

    fn build(&mut self) -> anyhow::Result<()> {
        for end in [self.a.clone(), self.b.clone()] {
            ip(&["netns", "add", &end.netns])?;
            self.made.push(end.netns.clone());
        }
        let (a, b) = (&self.a, &self.b);
        ip(&[
            "link", "add", &a.device, "netns", &a.netns, "type", "veth", "peer", "name", &b.device,
            "netns", &b.netns,
        ])?;
        for (end, address) in [(a, HOST_A), (b, HOST_B)] {
            let cidr = format!("{address}/30");
            ip(&["-n", &end.netns, "addr", "add", &cidr, "dev", &end.device])?;
            end.set_link(true)?;
            ip(&["-n", &end.netns, "link", "set", "lo", "up"])?;
        }
        Ok(())
    }
}

impl Drop for VethPair {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and with it the other end.
        for netns in self.made.drain(..).rev() {
            if let Err(e) = ip(&["netns", "del", &netns]) {
                eprintln!("bench bridge-bench: cannot remove network namespace {netns}: {e:#}");
            }
        }
    }
}

/// Runs `ip ARGS`; an error names the command and what it said.
fn ip(args: &[&str]) -> anyhow::Result<()> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .context("cannot run `ip` (iproute2)")?;
    if !out.status.success() {
        let said = String::from_utf8_lossy(&out.stderr);
        bail!("`ip {}` failed: {}", args.join(" "), said.trim());
    }
    Ok(())
}
