//! SROS2-compatible DDS Security keystores, made without a ROS install: a certificate authority, one
//! enclave (identity certificate, private key, permissions) per participant, and the domain's governance,
//! both documents signed with S/MIME by the permissions CA (OMG DDS Security 1.1, sections 9.3-9.4).
//! The layout is the one `ros2 security create_keystore` / `create_enclave` write, so a keystore made here
//! serves rclcpp/rclpy nodes whose DDS has security built in, and the other way round.
//!
//! In: a directory, an enclave name and the topics it may publish and subscribe ([`Grant`]). Out: files.
//! What a grant holds for the node and its peers is ROS knowledge and lives in `ros::enclave_grants`.

mod enclave_check;
mod identity;
mod keystore;
mod permissions;
mod signed_document;

pub use enclave_check::{check_enclave, EnclaveReport};
pub use keystore::{enclave_dir, missing_enclave_files, Keystore, KeystoreError, ENCLAVE_FILES};
pub use permissions::Grant;
