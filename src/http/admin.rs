//! Where the admin routes (`/v1/admin/*`: the key list, the model reload) are served, safe
//! by default: a server that checks no API keys does not let whoever reaches its port
//! reload the model.
//!
//! A listener serves one [`Scope`]. The main listener answers the admin routes only when
//! API keys are configured (they then need the admin role, see `auth`) and no admin
//! listener takes them; otherwise they answer 403 `forbidden` with what to configure.
//! An admin listener (`cyolo serve --admin-addr`, meant for loopback or a management
//! network) serves the admin routes alone, behind the keys too when there are keys.

use super::error::ApiError;
use crate::pipeline::PipelineError;
use axum::extract::{Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The refusal of the admin routes on a server with neither keys nor an admin listener.
const ADMIN_OFF: &str = "admin routes are off: start the server with --api-key-file (admin \
    role) or serve them on a separate listener with --admin-addr (loopback)";

/// Which routes a listener serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scope {
    /// Every route; the admin routes only with API keys (`cyolo serve` without
    /// `--admin-addr`, and [`super::router`]).
    #[default]
    All,
    /// Every route but the admin routes, which an admin listener serves (the main
    /// listener of `cyolo serve --admin-addr`).
    AllButAdmin,
    /// The admin routes alone (the listener of `--admin-addr`).
    Admin,
}

/// Whether `path` is an admin route (`/v1/admin` or below).
pub(super) fn is_admin_path(path: &str) -> bool {
    path == "/v1/admin" || path.starts_with("/v1/admin/")
}

/// Why a listener of `scope` refuses the admin routes (with keys configured or not);
/// `None`: it serves them.
pub(super) fn refusal(scope: Scope, keys: bool) -> Option<&'static str> {
    match scope {
        Scope::All if keys => None,
        Scope::All => Some(ADMIN_OFF),
        Scope::AllButAdmin => {
            Some("admin routes are served on the admin listener (--admin-addr), not on this one")
        }
        Scope::Admin => None,
    }
}

/// Logs at start what a listener of `scope` at `addr` does with the admin routes: off
/// (info), or served without keys on an address other than loopback (a warning).
pub(super) fn log_scope(scope: Scope, keys: bool, addr: std::net::SocketAddr) {
    match scope {
        Scope::All if !keys => tracing::info!("{}", ADMIN_OFF),
        Scope::Admin if !keys && !addr.ip().is_loopback() => tracing::warn!(
            %addr,
            "the admin listener checks no API keys and is not on loopback: whoever reaches \
             it can reload the model"
        ),
        Scope::Admin => tracing::info!(%addr, keys, "admin listening"),
        _ => {}
    }
}

/// The middleware of a listener that refuses the admin routes: 403 `forbidden` with
/// [`refusal`]'s reason on `/v1/admin/*`, everything else passes.
pub(super) async fn gate(State(reason): State<&'static str>, req: Request, next: Next) -> Response {
    if is_admin_path(req.uri().path()) {
        return ApiError::from(PipelineError::Forbidden(reason.into())).into_response();
    }
    next.run(req).await
}

/// The fallback of the admin listener: it serves `/v1/admin/*` only.
pub(super) async fn not_served_here() -> ApiError {
    PipelineError::NotFound("the admin listener serves /v1/admin/* only".into()).into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn admin_routes_need_keys_or_their_own_listener() {
        assert!(is_admin_path("/v1/admin"));
        assert!(is_admin_path("/v1/admin/reload"));
        assert!(!is_admin_path("/v1/administrator"));
        assert!(!is_admin_path("/v1/model"));
        assert_eq!(refusal(Scope::All, true), None);
        assert!(refusal(Scope::All, false).is_some_and(|r| r.contains("--admin-addr")));
        for keys in [false, true] {
            assert!(refusal(Scope::AllButAdmin, keys).is_some());
            assert_eq!(refusal(Scope::Admin, keys), None);
        }
    }
}
