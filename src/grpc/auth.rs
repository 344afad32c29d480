//! API keys over gRPC (with `cyolo serve --api-key-file`): an interceptor on the
//! `complex_yolo.v1.Detector` service. Every call needs a key of [`Role::Detect`] or
//! higher, as `authorization: Bearer KEY` or `x-api-key: KEY` metadata; a missing or
//! unknown key answers `UNAUTHENTICATED`, a key whose role is too low
//! `PERMISSION_DENIED`. Health and reflection are not intercepted (always open). Each
//! checked call counts in `cyolo_auth_requests_total{transport="grpc"}`.

use super::convert::status;
use crate::auth::{API_KEY_HEADER, KeySet, Role, bearer_token};
use crate::metrics::Metrics;
use crate::pipeline::{PipelineError, Transport};
use std::sync::Arc;
use tonic::metadata::MetadataMap;
use tonic::{Request, Status};

/// Checks each Detector call's key; lets every call through when no keys are configured.
#[derive(Clone, Debug)]
pub struct AuthInterceptor {
    keys: Option<Arc<KeySet>>,
    metrics: Arc<Metrics>,
}

impl AuthInterceptor {
    /// An interceptor over `keys` (`None`: no check), counting into `metrics`.
    pub fn new(keys: Option<Arc<KeySet>>, metrics: Arc<Metrics>) -> Self {
        AuthInterceptor { keys, metrics }
    }
}

/// The key of the call's metadata: the bearer token, else `x-api-key`.
fn presented_key(metadata: &MetadataMap) -> Option<&str> {
    let text = |name| metadata.get(name).and_then(|v| v.to_str().ok());
    text("authorization").and_then(bearer_token).or_else(|| {
        text(API_KEY_HEADER)
            .map(str::trim)
            .filter(|k| !k.is_empty())
    })
}

impl tonic::service::Interceptor for AuthInterceptor {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(keys) = &self.keys else {
            return Ok(request);
        };
        let checked = keys.authorize(presented_key(request.metadata()), Role::Detect);
        self.metrics.record_auth(Transport::Grpc, &checked);
        match checked {
            Ok(_) => Ok(request),
            Err(denial) => {
                tracing::debug!(client = denial.client(), %denial, "gRPC call refused");
                Err(status(&PipelineError::from(denial)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::service::Interceptor;

    fn call(i: &mut AuthInterceptor, metadata: &[(&'static str, &'static str)]) -> tonic::Code {
        let mut r = Request::new(());
        for (k, v) in metadata {
            r.metadata_mut().insert(*k, v.parse().unwrap());
        }
        match i.call(r) {
            Ok(_) => tonic::Code::Ok,
            Err(s) => s.code(),
        }
    }

    #[test]
    fn calls_need_a_known_key() {
        let metrics = Arc::new(Metrics::new().unwrap());
        let text = format!("ingest detect {}\n", crate::auth::hash_key("k1"));
        let keys = KeySet::parse(std::path::Path::new("k.txt"), &text).unwrap();
        let mut open = AuthInterceptor::new(None, metrics.clone());
        assert_eq!(call(&mut open, &[]), tonic::Code::Ok);
        let mut i = AuthInterceptor::new(Some(Arc::new(keys)), metrics);
        assert_eq!(call(&mut i, &[]), tonic::Code::Unauthenticated);
        assert_eq!(
            call(&mut i, &[("authorization", "Bearer k2")]),
            tonic::Code::Unauthenticated
        );
        assert_eq!(
            call(&mut i, &[("authorization", "Bearer k1")]),
            tonic::Code::Ok
        );
        assert_eq!(call(&mut i, &[("x-api-key", "k1")]), tonic::Code::Ok);
    }
}
