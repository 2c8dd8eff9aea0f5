//! The API's users: `POST /v1/tokens` (a new named token with a role; the token is shown
//! once, in the answer), `GET /v1/tokens`, `DELETE /v1/tokens/{name}` (revoke). Admins only
//! (`http/policy.rs`). The token is stored as its SHA-256 ([`crate::access`]), made live in
//! memory only once its row is committed, and forgotten in memory once its row is deleted.

use crate::access::{self, Caller, Role};
use crate::farm::Farm;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::ErrorBody;
use crate::store::TokenRecord;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::{Extension, Json};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(create_token, list_tokens)).routes(routes!(revoke_token))
}

/// The body of `POST /v1/tokens`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateToken {
    /// 1 to 64 letters, digits, '.', '_' or '-'; unique; not `admin` (serve --token's).
    pub name: String,
    pub role: Role,
}

/// A token as listed (never the token itself). Open to more fields: [`CreatedToken`] adds
/// the token to it.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct TokenInfo {
    pub name: String,
    pub role: Role,
    /// Unix seconds.
    pub created_at: f64,
    /// The caller who made it (`null` on an open farm).
    #[schema(required = true)]
    pub created_by: Option<String>,
}

/// The answer to `POST /v1/tokens`: the token, shown this once.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CreatedToken {
    #[serde(flatten)]
    pub info: TokenInfo,
    /// Send it as `Authorization: Bearer <token>`; the farm keeps only its SHA-256.
    pub token: String,
}

/// `GET /v1/tokens`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TokenList {
    /// Oldest first.
    pub tokens: Vec<TokenInfo>,
}

fn info(t: TokenRecord) -> Option<TokenInfo> {
    Some(TokenInfo { role: Role::parse(&t.role)?, name: t.name, created_at: t.created_at, created_by: t.created_by })
}

async fn blocking<T: Send + 'static>(what: &str, f: impl FnOnce() -> Result<T, crate::store::StoreError> + Send + 'static) -> ApiResult<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|_| RequestError::Internal(format!("{what}: the store panicked")))?
        .map_err(|e| RequestError::storage(what, &e).into())
}

/// Make a named token with a role. On an open farm (no `--token`, no tokens yet) the first
/// token must be an admin's: any token closes the farm, and without an admin nobody could
/// manage it.
#[utoipa::path(post, path = "/v1/tokens", operation_id = "createToken", tag = "access",
    request_body = CreateToken,
    responses(
        (status = 201, description = "Made: the token (shown once) and its name and role.", body = CreatedToken),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
        (status = 409, description = "A token of that name exists, or the first token of an open farm is not an admin's.", body = ErrorBody),
        (status = 422, description = "Not {\"name\", \"role\"}, or a bad name.", body = ErrorBody),
    ))]
async fn create_token(
    State(farm): State<Arc<Farm>>,
    Extension(caller): Extension<Caller>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<(StatusCode, Json<CreatedToken>)> {
    let req: CreateToken = serde_json::from_slice(&body?).map_err(|e| {
        RequestError::InvalidSettings(format!("the body must be {{\"name\": \"…\", \"role\": \"viewer\"|\"submitter\"|\"admin\"}}: {e}"))
    })?;
    access::check_name(&req.name).map_err(RequestError::InvalidSettings)?;
    if farm.access.is_open() && req.role != Role::Admin {
        return Err(RequestError::Conflict(format!(
            "this farm is open (no --token, no tokens): its first token closes it, so it must be an admin's (asked: {})",
            req.role.name()
        ))
        .into());
    }
    let (token, hash, rec) = access::mint(&req.name, req.role, caller.name.clone())
        .map_err(|e| RequestError::Internal(format!("no randomness for a token: {e}")))?;
    let store = farm.store.clone();
    let stored = rec.clone();
    if !blocking("cannot store the token", move || store.insert_token_now(&stored)).await? {
        return Err(RequestError::Conflict(format!("a token named {:?} exists: revoke it first, or choose another name", req.name)).into());
    }
    farm.access.add(hash, req.name.clone(), req.role);
    let info = TokenInfo { name: rec.name, role: req.role, created_at: rec.created_at, created_by: rec.created_by };
    Ok((StatusCode::CREATED, Json(CreatedToken { info, token })))
}

/// The tokens: names, roles and who made them (never the tokens).
#[utoipa::path(get, path = "/v1/tokens", operation_id = "listTokens", tag = "access",
    responses(
        (status = 200, description = "The tokens, oldest first.", body = TokenList),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
    ))]
async fn list_tokens(State(farm): State<Arc<Farm>>) -> ApiResult<Json<TokenList>> {
    let store = farm.store.clone();
    let rows = blocking("cannot read the tokens", move || store.load_tokens()).await?;
    Ok(Json(TokenList { tokens: rows.into_iter().filter_map(info).collect() }))
}

/// Revoke a token: it stops working at once. The last admin token of a farm without
/// `--token` is kept (409): nobody could manage the farm without it.
#[utoipa::path(delete, path = "/v1/tokens/{name}", operation_id = "revokeToken", tag = "access",
    params(("name" = String, Path, description = "The token's name.")),
    responses(
        (status = 204, description = "Revoked."),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
        (status = 404, description = "No token of that name.", body = ErrorBody),
        (status = 409, description = "The last admin token of a farm without --token.", body = ErrorBody),
    ))]
async fn revoke_token(State(farm): State<Arc<Farm>>, path: Result<Path<String>, PathRejection>) -> ApiResult<StatusCode> {
    let Path(name) = path?;
    let not_found = || RequestError::TokenNotFound(name.clone());
    let Some(role) = farm.access.role_of(&name) else {
        return Err(not_found().into());
    };
    if role == Role::Admin && !farm.access.has_farm_token() && farm.access.admin_tokens() == 1 {
        return Err(RequestError::Conflict(format!(
            "{name} is this farm's last admin token and the farm has no --token: make another admin token first"
        ))
        .into());
    }
    let store = farm.store.clone();
    let key = name.clone();
    if !blocking("cannot revoke the token", move || store.delete_token_now(&key)).await? {
        return Err(not_found().into());
    }
    farm.access.remove(&name);
    Ok(StatusCode::NO_CONTENT)
}
