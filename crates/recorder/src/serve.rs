//! Serving a recording from this process ([`crate::RerunSink::Serve`]): the Rerun SDK's gRPC
//! server (`serve_grpc`), for a run on a machine without a display that a viewer elsewhere
//! connects to, typically through an SSH tunnel (Rerun's guide "View data from a remote or
//! headless machine").
//!
//! The server buffers what it is sent, up to [`ServeOptions::memory_limit`] (then the oldest
//! temporal data is dropped first; static data last), so a viewer that connects late still gets
//! the run from its start. It lives until the process exits: one server per address and
//! process, shared by every recording made there (a Python session's episodes each appear in a
//! connected viewer as a recording of their own), never shut down when a recording ends, so that
//! the caller can keep the process alive after the run for a late viewer (`--serve-linger`).

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rerun::grpc_server::GrpcServerSink;
use rerun::log::{ChunkBatcherConfig, LogMsg};
use rerun::sink::{LogSink, SinkFlushError};

use crate::RecorderError;

/// Rerun's default gRPC port (the SDK's `DEFAULT_SERVER_PORT`, the port `rerun --connect`
/// connects to without a URL).
pub const DEFAULT_SERVE_PORT: u16 = 9876;

/// Default bound on the data the server keeps for late viewers: 1 GiB, the default of the `rerun`
/// CLI's `--server-memory-limit` and of the SDK's `ServerOptions` (the SDK's `serve_grpc()`
/// without options takes 25 % of the machine's RAM, a lot on a shared learning server).
pub const DEFAULT_SERVE_MEMORY_LIMIT: &str = "1GiB";

/// How long the server thread may take to listen once started.
const LISTEN_TIMEOUT: Duration = Duration::from_secs(5);

/// Where and how a recording is served.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServeOptions {
    /// Address the server listens on: `0.0.0.0` (every interface, the SDK's default) or
    /// `127.0.0.1` (this machine only: an SSH tunnel still reaches it, the network does not).
    pub bind: IpAddr,
    /// TCP port (default [`DEFAULT_SERVE_PORT`]).
    pub port: u16,
    /// Bound on the buffered data, as Rerun writes it: `"1GiB"`, `"500MB"`, `"25%"` (of the
    /// machine's RAM), `"unlimited"`. When reached, the oldest logged data is dropped, so a
    /// viewer connecting later no longer sees the start of the run; static data (the robot, the
    /// board, the camera's pinhole) goes last.
    pub memory_limit: String,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            bind: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            port: DEFAULT_SERVE_PORT,
            memory_limit: DEFAULT_SERVE_MEMORY_LIMIT.to_owned(),
        }
    }
}

impl ServeOptions {
    /// The socket address listened on.
    pub fn addr(&self) -> SocketAddr {
        SocketAddr::new(self.bind, self.port)
    }

    /// The viewer's URL on the machine that runs it, once the port is forwarded there (or on
    /// this machine): `rerun+http://127.0.0.1:PORT/proxy`.
    pub fn connect_url(&self) -> String {
        format!("rerun+http://127.0.0.1:{}/proxy", self.port)
    }

    /// The command that connects a viewer: `rerun --connect rerun+http://127.0.0.1:PORT/proxy`.
    pub fn connect_command(&self) -> String {
        format!("rerun --connect {}", self.connect_url())
    }

    /// The SSH port forward of Rerun's remote-viewing guide, run on the laptop:
    /// `ssh -L PORT:localhost:PORT user@server` (`user@server`: how that machine is reached; the
    /// bind address instead of `localhost` when the server listens on one other than loopback
    /// or every interface).
    pub fn ssh_tunnel_command(&self) -> String {
        let target = match self.bind {
            ip if ip.is_unspecified() || ip == IpAddr::V4(Ipv4Addr::LOCALHOST) => {
                "localhost".to_owned()
            }
            IpAddr::V6(ip) => format!("[{ip}]"),
            IpAddr::V4(ip) => ip.to_string(),
        };
        format!("ssh -L {p}:{target}:{p} user@server", p = self.port)
    }

    /// What to tell the user before the run starts: where the recording is served, how much is
    /// kept, and the two commands that watch it from another machine.
    pub fn instructions(&self) -> String {
        format!(
            "Rerun: serving the recording over gRPC on {addr} (kept in memory up to {limit} for \
             viewers that connect late, the oldest data dropped first; the server stops when this \
             process exits).\n\
             Watch it from your laptop: forward the port, then connect a viewer (on this machine, \
             the second line alone):\n\
             \x20 {ssh}\n\
             \x20 {connect}",
            addr = self.addr(),
            limit = self.memory_limit,
            ssh = self.ssh_tunnel_command(),
            connect = self.connect_command(),
        )
    }

    fn parsed_memory_limit(&self) -> Result<rerun::MemoryLimit, RecorderError> {
        rerun::MemoryLimit::parse(self.memory_limit.trim()).map_err(|message| {
            RecorderError::BadMemoryLimit {
                limit: self.memory_limit.clone(),
                message,
            }
        })
    }
}

/// A server of this process.
struct Server {
    addr: SocketAddr,
    sink: Arc<GrpcServerSink>,
}

/// The servers started so far; never dropped, so each lives until the process exits.
static SERVERS: Mutex<Vec<Server>> = Mutex::new(Vec::new());

/// A recording's handle on a shared server: what the recording stream owns and drops, while the
/// server itself stays up.
struct SharedServerSink(Arc<GrpcServerSink>);

impl LogSink for SharedServerSink {
    fn send(&self, msg: LogMsg) {
        self.0.send(msg);
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        self.0.flush_blocking(timeout)
    }

    fn default_batcher_config(&self) -> ChunkBatcherConfig {
        self.0.default_batcher_config()
    }
}

/// The sink of a recording served as `options` asks, and `true` when this call started the server
/// (`false`: one this process started before at the same address, whose memory limit stands).
/// Errors: a malformed memory limit, a port that cannot be bound (in use, or privileged), a
/// server that does not listen within a few seconds.
pub(crate) fn server_sink(
    options: &ServeOptions,
) -> Result<(Box<dyn LogSink>, bool), RecorderError> {
    let memory_limit = options.parsed_memory_limit()?;
    let addr = options.addr();
    let mut servers = SERVERS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(s) = servers.iter().find(|s| s.addr == addr) {
        return Ok((Box::new(SharedServerSink(s.sink.clone())), false));
    }
    // The SDK binds in its server thread and only logs a failure there (the recording would then
    // go nowhere), so the port is tried here first.
    drop(
        TcpListener::bind(addr).map_err(|source| RecorderError::ServeBind {
            addr: addr.to_string(),
            source,
        })?,
    );
    let server_options = rerun::ServerOptions {
        memory_limit,
        ..Default::default()
    };
    let sink = GrpcServerSink::new(&options.bind.to_string(), options.port, server_options)
        .map_err(|err| RecorderError::ServeBind {
            addr: addr.to_string(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, err),
        })?;
    wait_for_listen(addr)?;
    let sink = Arc::new(sink);
    servers.push(Server {
        addr,
        sink: sink.clone(),
    });
    Ok((Box::new(SharedServerSink(sink)), true))
}

/// Waits until the server accepts connections at `addr` (its loopback for an unspecified
/// address), so that the printed commands work once printed.
fn wait_for_listen(addr: SocketAddr) -> Result<(), RecorderError> {
    let probe = match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), addr.port())
        }
        IpAddr::V6(ip) if ip.is_unspecified() => {
            SocketAddr::new(IpAddr::V6(Ipv6Addr::LOCALHOST), addr.port())
        }
        _ => addr,
    };
    let start = Instant::now();
    while TcpStream::connect_timeout(&probe, Duration::from_millis(200)).is_err() {
        if start.elapsed() > LISTEN_TIMEOUT {
            return Err(RecorderError::ServeBind {
                addr: addr.to_string(),
                source: std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    format!(
                        "the gRPC server was not listening after {:.0} s",
                        LISTEN_TIMEOUT.as_secs_f64()
                    ),
                ),
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_name_the_port() {
        let o = ServeOptions {
            port: 9999,
            ..ServeOptions::default()
        };
        assert_eq!(
            o.connect_command(),
            "rerun --connect rerun+http://127.0.0.1:9999/proxy"
        );
        assert_eq!(
            o.ssh_tunnel_command(),
            "ssh -L 9999:localhost:9999 user@server"
        );
        let lan = ServeOptions {
            bind: "10.1.2.3".parse().unwrap(),
            ..o.clone()
        };
        assert_eq!(
            lan.ssh_tunnel_command(),
            "ssh -L 9999:10.1.2.3:9999 user@server"
        );
        let v6 = ServeOptions {
            bind: "::1".parse().unwrap(),
            ..o
        };
        assert_eq!(
            v6.ssh_tunnel_command(),
            "ssh -L 9999:[::1]:9999 user@server"
        );
    }

    #[test]
    fn a_bad_memory_limit_is_an_error() {
        let o = ServeOptions {
            memory_limit: "lots".into(),
            ..ServeOptions::default()
        };
        assert!(matches!(
            o.parsed_memory_limit(),
            Err(RecorderError::BadMemoryLimit { .. })
        ));
        for ok in ["1GiB", "500MB", "25%", "unlimited"] {
            let o = ServeOptions {
                memory_limit: ok.into(),
                ..ServeOptions::default()
            };
            assert!(o.parsed_memory_limit().is_ok(), "{ok}");
        }
    }
}
