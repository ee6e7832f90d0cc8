//! DDS security for the node's participant, set up as rcl sets it up (ROS 2 "Security" design): with
//! `ROS_SECURITY_ENABLE=true` the participant takes its identity, permissions and the governance from
//! the enclave directory `ROS_SECURITY_KEYSTORE/enclaves/<enclave>`, where the enclave is
//! `ROS_SECURITY_ENCLAVE_OVERRIDE`, else `--ros-args --enclave`, else `/`. `ROS_SECURITY_STRATEGY=Enforce`
//! refuses to start without a valid enclave; otherwise (Permissive, rcl's default) a missing enclave
//! means an unsecured participant, said at start-up. Not enabled, the node says once that the domain is
//! unauthenticated.

use super::ros_args::RosArgs;
use crate::security::{enclave_dir, missing_enclave_files, ENCLAVE_FILES};
use ros2_client::ContextOptions;
use std::path::{Path, PathBuf};

/// How the node's participant is secured, decided before it exists.
#[derive(Debug, Clone, PartialEq)]
pub enum Security {
    Off,
    /// DDS Security with the files of this enclave directory.
    Enclave {
        enclave: String,
        dir: PathBuf,
    },
}

#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    #[error("ROS_SECURITY_STRATEGY=Enforce but ROS_SECURITY_KEYSTORE is not set: point it at the keystore (`playfusion security create-keystore DIR`)")]
    NoKeystore,
    #[error("ROS_SECURITY_STRATEGY=Enforce: enclave {enclave} ({dir}) lacks {missing}; make it with `playfusion security create-enclave KEYSTORE {enclave} --role node` (an enclave needs {all})")]
    MissingFiles { enclave: String, dir: PathBuf, missing: String, all: String },
    #[error("ROS_SECURITY_STRATEGY={0:?}: expected Enforce or Permissive")]
    BadStrategy(String),
}

/// Reads the ROS_SECURITY_* variables through `var` (std::env::var in the node; a map in tests).
pub fn decide(ros_args: &RosArgs, var: impl Fn(&str) -> Option<String>) -> Result<Security, SecurityError> {
    if var("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
        return Ok(Security::Off);
    }
    let enforce = match var("ROS_SECURITY_STRATEGY").as_deref() {
        Some("Enforce") => true,
        None | Some("") | Some("Permissive") => false,
        Some(other) => return Err(SecurityError::BadStrategy(other.into())),
    };
    let enclave = var("ROS_SECURITY_ENCLAVE_OVERRIDE").or_else(|| ros_args.enclave.clone()).unwrap_or_else(|| "/".into());
    let Some(keystore) = var("ROS_SECURITY_KEYSTORE").filter(|k| !k.is_empty()) else {
        if enforce {
            return Err(SecurityError::NoKeystore);
        }
        tracing::warn!("ROS_SECURITY_ENABLE=true but ROS_SECURITY_KEYSTORE is not set (Permissive): the node runs UNSECURED");
        return Ok(Security::Off);
    };
    let dir = enclave_dir(keystore.as_ref(), &enclave);
    let missing = missing_enclave_files(&dir);
    if missing.is_empty() {
        if let Some(kind) = payload_protection(&dir) {
            tracing::warn!(
                "{}/governance.p7s protects each payload ({kind}, as `ros2 security` writes it): RustDDS 0.15 cannot decode such a sample \
                 once it is fragmented, so camera frames over about 1 kB will not arrive. Use the governance of `playfusion security \
                 create-keystore`, or set data_protection_kind to NONE (metadata_protection_kind ENCRYPT still encrypts the data)",
                dir.display()
            );
        }
        return Ok(Security::Enclave { enclave, dir });
    }
    if enforce {
        return Err(SecurityError::MissingFiles { enclave, dir, missing: missing.join(", "), all: ENCLAVE_FILES.join(", ") });
    }
    tracing::warn!(
        "enclave {enclave} ({}) lacks {} (Permissive): the node runs UNSECURED; ROS_SECURITY_STRATEGY=Enforce refuses to",
        dir.display(),
        missing.join(", ")
    );
    Ok(Security::Off)
}

/// The governance's payload protection when it is not NONE (docs/security.md "Running securely": RustDDS 0.15
/// loses fragmented samples whose payload is encrypted or signed).
fn payload_protection(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("governance.p7s")).ok()?;
    let kinds: Vec<&str> = text.split("<data_protection_kind>").skip(1).filter_map(|r| r.split('<').next()).map(str::trim).collect();
    kinds.into_iter().find(|k| *k != "NONE").map(String::from)
}

/// The participant's options: the domain, and the enclave's files when secured.
pub fn context_options(security: &Security, domain_id: u16) -> ContextOptions {
    let options = ContextOptions::new().domain_id(domain_id);
    match security {
        Security::Off => {
            tracing::warn!(
                "DDS security is off: any participant on ROS domain {domain_id} can send this node instructions and read its commands \
                 (docs/security.md: ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce)"
            );
            options
        }
        Security::Enclave { enclave, dir } => {
            tracing::info!("DDS security on: enclave {enclave} ({}), domain {domain_id}", dir.display());
            // SROS2 keys are not password-protected.
            options.enable_security(dir, String::new())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn decide_with(vars: &[(&str, &str)], args: &str) -> Result<Security, SecurityError> {
        let vars: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        let a = RosArgs::parse(&args.split_whitespace().map(String::from).collect::<Vec<_>>()).unwrap();
        decide(&a, |k| vars.get(k).cloned())
    }

    #[test]
    fn enforce_without_a_usable_enclave_refuses_and_names_what_is_missing() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = tmp.path().to_str().unwrap();
        assert_eq!(decide_with(&[], "").unwrap(), Security::Off);
        assert!(matches!(
            decide_with(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce")], ""),
            Err(SecurityError::NoKeystore)
        ));
        let enforce = [("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", ks)];
        let err = decide_with(&enforce, "--ros-args --enclave /playfusion").unwrap_err().to_string();
        assert!(err.contains("enclave /playfusion") && err.contains("cert.pem") && err.contains("create-enclave"), "{err}");
        // Permissive (the default) runs unsecured instead.
        assert_eq!(decide_with(&enforce[..1], "").unwrap(), Security::Off);
        assert_eq!(decide_with(&[enforce[0], enforce[2]], "--ros-args -e /playfusion").unwrap(), Security::Off);
        assert!(matches!(decide_with(&[enforce[0], ("ROS_SECURITY_STRATEGY", "enforce")], ""), Err(SecurityError::BadStrategy(_))));
    }

    #[test]
    fn a_governance_that_encrypts_payloads_is_noticed() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = crate::security::Keystore::create(tmp.path()).unwrap();
        let dir = ks.create_enclave("/a", &crate::security::Grant::default()).unwrap();
        assert_eq!(payload_protection(&dir), None, "this tool's governance");
        let sros2_like = std::fs::read_to_string(tmp.path().join("enclaves/governance.p7s"))
            .unwrap()
            .replace("<data_protection_kind>NONE", "<data_protection_kind>ENCRYPT");
        std::fs::remove_file(dir.join("governance.p7s")).unwrap();
        std::fs::write(dir.join("governance.p7s"), sros2_like).unwrap();
        assert_eq!(payload_protection(&dir).as_deref(), Some("ENCRYPT"));
    }

    #[test]
    fn the_override_variable_wins_over_the_enclave_argument() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = crate::security::Keystore::create(tmp.path()).unwrap();
        let dir = ks.create_enclave("/b", &crate::security::Grant::default()).unwrap();
        let k = tmp.path().to_str().unwrap();
        let vars = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_KEYSTORE", k),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/b"),
        ];
        assert_eq!(decide_with(&vars, "--ros-args --enclave /a").unwrap(), Security::Enclave { enclave: "/b".into(), dir });
    }
}
