//! Bearer-token authentication: an interceptor that checks
//! `authorization: Bearer <token>` and records the granted [`Access`] in the
//! request extensions, and [`require`], which each method calls with the
//! access it needs.
//!
//! With no token configured every request is granted [`Access::Write`].

use std::sync::Arc;

use tonic::service::Interceptor;
use tonic::{Request, Status};

use crate::config::AuthConfig;
use crate::error::{ReplayError, to_status};

/// What a token allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Access {
    /// `Sample`, `Info`, `GetWeights`, `WatchWeights`.
    Read,
    /// Every method.
    Write,
}

/// Checks bearer tokens; cheap to clone.
#[derive(Clone)]
pub struct AuthInterceptor {
    write_token: Option<Arc<str>>,
    read_token: Option<Arc<str>>,
}

impl std::fmt::Debug for AuthInterceptor {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("AuthInterceptor")
            .field("enabled", &self.enabled())
            .finish()
    }
}

impl AuthInterceptor {
    /// An interceptor for the configured tokens.
    pub fn new(config: &AuthConfig) -> Self {
        Self {
            write_token: config.write_token.as_deref().map(Arc::from),
            read_token: config.read_token.as_deref().map(Arc::from),
        }
    }

    /// True when tokens are checked.
    pub fn enabled(&self) -> bool {
        self.write_token.is_some() || self.read_token.is_some()
    }

    /// The access granted to a request's metadata.
    pub fn check(&self, metadata: &tonic::metadata::MetadataMap) -> Result<Access, ReplayError> {
        if !self.enabled() {
            return Ok(Access::Write);
        }
        let Some(header) = metadata.get("authorization") else {
            return Err(ReplayError::Unauthenticated(
                "missing authorization metadata",
            ));
        };
        let Ok(header) = header.to_str() else {
            return Err(ReplayError::Unauthenticated(
                "authorization metadata is not ascii",
            ));
        };
        let Some(token) = header.strip_prefix("Bearer ") else {
            return Err(ReplayError::Unauthenticated(
                "authorization metadata is not `Bearer <token>`",
            ));
        };
        if matches(self.write_token.as_deref(), token) {
            return Ok(Access::Write);
        }
        if matches(self.read_token.as_deref(), token) {
            return Ok(Access::Read);
        }
        Err(ReplayError::Unauthenticated("unknown token"))
    }
}

impl Interceptor for AuthInterceptor {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        let access = self
            .check(request.metadata())
            .map_err(|error| to_status(&error))?;
        request.extensions_mut().insert(access);
        Ok(request)
    }
}

/// Fails unless the interceptor granted at least `needed`.
pub fn require<T>(request: &Request<T>, needed: Access) -> Result<(), ReplayError> {
    match request.extensions().get::<Access>() {
        None => Err(ReplayError::Unauthenticated(
            "request did not pass authentication",
        )),
        Some(granted) if *granted >= needed => Ok(()),
        Some(_) => Err(ReplayError::PermissionDenied(
            "the read-only token cannot call this method",
        )),
    }
}

/// Compares in time independent of where the strings differ.
fn matches(expected: Option<&str>, given: &str) -> bool {
    let Some(expected) = expected else {
        return false;
    };
    if expected.len() != given.len() {
        return false;
    }
    expected
        .bytes()
        .zip(given.bytes())
        .fold(0u8, |difference, (left, right)| difference | (left ^ right))
        == 0
}

/// Client-side interceptor that adds `authorization: Bearer <token>`.
#[derive(Clone, Default)]
pub struct BearerToken {
    header: Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>,
}

impl std::fmt::Debug for BearerToken {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("BearerToken")
            .field("set", &self.header.is_some())
            .finish()
    }
}

impl BearerToken {
    /// A token to send; none sends nothing.
    pub fn new(token: Option<&str>) -> Result<Self, ReplayError> {
        let header = token
            .map(|token| {
                format!("Bearer {token}")
                    .parse()
                    .map_err(|_| ReplayError::Config("token is not printable ascii".into()))
            })
            .transpose()?;
        Ok(Self { header })
    }
}

impl Interceptor for BearerToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(header) = &self.header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    }
}
