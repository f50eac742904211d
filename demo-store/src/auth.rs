//! The optional bearer token that guards writes (reads stay open): pofd-proto's, shared with
//! the learner's actor service.

pub use pofd_proto::auth::Auth;
