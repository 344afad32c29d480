//! Kernel receive timestamps for a sensor's UDP socket (Linux `SO_TIMESTAMPNS`): when
//! the kernel took each datagram off the network, not when the receive thread got round to
//! reading it. On a loaded machine the thread may wait for a core while packets sit in the
//! socket buffer; a rotation's arrival (its capture time, the start of every latency the
//! server reports) is then the kernel's time of its last packet, and the wait is its own
//! figure (`cyolo_sensor_stage_duration_seconds{stage="socket"}`).
//!
//! Where the option is not there (another OS, or the kernel refuses it) datagrams are
//! read without a stamp and a rotation arrives when it is read, as before. Linux turns
//! stamping on arrival on shortly after the first socket asks for it (a deferred switch);
//! a datagram that arrived before then is stamped when it is read, which comes to the same.

use std::net::UdpSocket;
use std::time::{Duration, Instant, SystemTime};

/// A stamp further from the reading than this is not trusted (the wall clock was stepped
/// between the two): the reading's own time stands in for it.
pub const MAX_WAIT: Duration = Duration::from_secs(5);

/// Asks the kernel to stamp every datagram `socket` receives; whether it will.
pub fn enable(socket: &UdpSocket) -> bool {
    imp::enable(socket)
}

/// Receives one datagram into `buf` (honouring the socket's read timeout): its length and
/// the kernel's receive time when the socket stamps datagrams.
pub fn recv(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<(usize, Option<SystemTime>)> {
    imp::recv(socket, buf)
}

/// When a datagram stamped `kernel` (the wall clock) arrived on the monotonic clock,
/// given that it was read at `read` (monotonic) and `read_wall` (wall clock); with the time
/// it waited in the socket buffer. No stamp, a stamp after the reading or one more than
/// [`MAX_WAIT`] before it: the reading's time, no wait.
pub fn arrival(
    kernel: Option<SystemTime>,
    read: Instant,
    read_wall: SystemTime,
) -> (Instant, Duration) {
    let waited = kernel
        .and_then(|k| read_wall.duration_since(k).ok())
        .filter(|w| *w <= MAX_WAIT);
    match waited.and_then(|w| read.checked_sub(w).map(|at| (at, w))) {
        Some(found) => found,
        None => (read, Duration::ZERO),
    }
}

#[cfg(target_os = "linux")]
mod imp {
    use nix::sys::socket::{
        ControlMessageOwned, MsgFlags, recvmsg, setsockopt, sockopt::ReceiveTimestampns,
    };
    use nix::sys::time::TimeSpec;
    use std::io::IoSliceMut;
    use std::net::UdpSocket;
    use std::os::fd::AsRawFd;
    use std::time::{Duration, SystemTime};

    pub fn enable(socket: &UdpSocket) -> bool {
        setsockopt(socket, ReceiveTimestampns, &true).is_ok()
    }

    pub fn recv(
        socket: &UdpSocket,
        buf: &mut [u8],
    ) -> std::io::Result<(usize, Option<SystemTime>)> {
        let mut space = nix::cmsg_space!(TimeSpec);
        let mut iov = [IoSliceMut::new(buf)];
        let msg = recvmsg::<()>(
            socket.as_raw_fd(),
            &mut iov,
            Some(&mut space),
            MsgFlags::empty(),
        )
        .map_err(std::io::Error::from)?;
        let stamp = msg.cmsgs().ok().and_then(|mut all| {
            all.find_map(|c| match c {
                ControlMessageOwned::ScmTimestampns(ts) => {
                    let secs = u64::try_from(ts.tv_sec()).ok()?;
                    let nanos = u32::try_from(ts.tv_nsec()).ok()?;
                    SystemTime::UNIX_EPOCH.checked_add(Duration::new(secs, nanos))
                }
                _ => None,
            })
        });
        Ok((msg.bytes, stamp))
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use std::net::UdpSocket;
    use std::time::SystemTime;

    pub fn enable(_socket: &UdpSocket) -> bool {
        false
    }

    pub fn recv(
        socket: &UdpSocket,
        buf: &mut [u8],
    ) -> std::io::Result<(usize, Option<SystemTime>)> {
        socket.recv_from(buf).map(|(n, _)| (n, None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair() -> (UdpSocket, UdpSocket) {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.connect(rx.local_addr().unwrap()).unwrap();
        (rx, tx)
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_datagram_left_in_the_buffer_keeps_the_time_it_came() {
        let (rx, tx) = pair();
        assert!(enable(&rx), "SO_TIMESTAMPNS refused");
        // The kernel stamps datagrams on arrival once its deferred switch is on (when no
        // other socket had it on, a moment after this one asked): probe until it is.
        let mut buf = [0u8; 64];
        let on = (0..100).any(|_| {
            tx.send(b"probe").unwrap();
            std::thread::sleep(Duration::from_millis(20));
            let (_, stamp) = recv(&rx, &mut buf).unwrap();
            let waited = stamp.and_then(|k| SystemTime::now().duration_since(k).ok());
            waited.is_some_and(|w| w >= Duration::from_millis(15))
        });
        assert!(on, "the kernel never stamped a datagram on arrival");
        let before = SystemTime::now();
        tx.send(b"first").unwrap();
        // It sits in the socket buffer while the reader is away.
        std::thread::sleep(Duration::from_millis(120));
        let (n, stamp) = recv(&rx, &mut buf).unwrap();
        let (read, read_wall) = (Instant::now(), SystemTime::now());
        assert_eq!(&buf[..n], b"first");
        let stamp = stamp.expect("no kernel timestamp");
        assert!(
            stamp >= before - Duration::from_millis(5),
            "{stamp:?} before the send"
        );
        let (at, waited) = arrival(Some(stamp), read, read_wall);
        // At least the sleep: the stamp is the kernel's, not the reading's.
        assert!(waited >= Duration::from_millis(100), "waited {waited:?}");
        assert!(waited <= MAX_WAIT);
        assert_eq!(read.duration_since(at), waited);
    }

    #[test]
    fn without_the_option_a_datagram_has_no_stamp() {
        let (rx, tx) = pair();
        tx.send(b"x").unwrap();
        let mut buf = [0u8; 8];
        let (n, stamp) = recv(&rx, &mut buf).unwrap();
        assert_eq!((n, stamp), (1, None));
    }

    #[test]
    fn a_read_timeout_is_an_error_of_its_kind() {
        let (rx, _tx) = pair();
        rx.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let e = recv(&rx, &mut [0u8; 8]).unwrap_err();
        assert!(
            matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ),
            "{e:?}"
        );
    }

    #[test]
    fn untrusted_stamps_fall_back_to_the_reading() {
        let (read, wall) = (Instant::now(), SystemTime::now());
        assert_eq!(arrival(None, read, wall), (read, Duration::ZERO));
        // From the future (the clock stepped back) or too old (stepped forward).
        let ahead = wall + Duration::from_millis(30);
        assert_eq!(arrival(Some(ahead), read, wall), (read, Duration::ZERO));
        let stale = wall - MAX_WAIT - Duration::from_secs(1);
        assert_eq!(arrival(Some(stale), read, wall), (read, Duration::ZERO));
        let fresh = wall - Duration::from_millis(7);
        let (at, w) = arrival(Some(fresh), read, wall);
        assert_eq!(
            (read - at, w),
            (Duration::from_millis(7), Duration::from_millis(7))
        );
    }
}
