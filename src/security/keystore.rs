//! The SROS2 keystore layout, as `ros2 security create_keystore` and `create_enclave` write it:
//!
//! ```text
//! KEYSTORE/public/ca.cert.pem            the CA (identity_ca / permissions_ca.cert.pem link to it)
//! KEYSTORE/private/ca.key.pem            its key: keep it off the robot
//! KEYSTORE/enclaves/governance.{xml,p7s} the domain's rules, signed
//! KEYSTORE/enclaves/<ENCLAVE>/           cert.pem, key.pem, permissions.{xml,p7s}, and links to
//!                                        governance.p7s, identity_ca.cert.pem, permissions_ca.cert.pem
//! ```
//!
//! One CA serves as both identity and permissions CA, as in SROS2.

use super::identity::{self, Identity, VALIDITY_DAYS};
use super::permissions::{self, Grant};
use super::signed_document;
use openssl::pkey::PKey;
use openssl::x509::X509;
use std::path::{Path, PathBuf};

/// The files a participant reads from its enclave directory (rmw_dds_common's names).
pub const ENCLAVE_FILES: [&str; 6] =
    ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"];

#[derive(Debug, thiserror::Error)]
pub enum KeystoreError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("OpenSSL failed while {doing}: {source}")]
    Crypto { doing: &'static str, source: openssl::error::ErrorStack },
    #[error("{0} already holds a keystore (public/ca.cert.pem); remove it or choose another directory")]
    Exists(PathBuf),
    #[error(
        "{0} is not a keystore (no public/ca.cert.pem or private/ca.key.pem): make one with `playfusion security create-keystore {0}`"
    )]
    NotAKeystore(PathBuf),
    #[error("enclave name {0:?}: expected an absolute ROS name such as /playfusion or /lab/operator (letters, digits and _ between the slashes)")]
    BadEnclaveName(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeystoreError + '_ {
    move |source| KeystoreError::Io { path: path.to_path_buf(), source }
}

fn crypto(doing: &'static str) -> impl FnOnce(openssl::error::ErrorStack) -> KeystoreError {
    move |source| KeystoreError::Crypto { doing, source }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), KeystoreError> {
    std::fs::write(path, bytes).map_err(io(path))
}

/// A relative symlink `link` -> `target` (both inside the keystore), replacing an old one.
fn link(target: &Path, link: &Path) -> Result<(), KeystoreError> {
    let from = link.parent().expect("a link inside the keystore");
    let depth = from.components().count() - common_prefix(from, target);
    let rest: PathBuf = target.components().skip(common_prefix(from, target)).collect();
    let relative: PathBuf = std::iter::repeat_n(Path::new(".."), depth).collect::<PathBuf>().join(rest);
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&relative, link).map_err(io(link))
}

fn common_prefix(a: &Path, b: &Path) -> usize {
    a.components().zip(b.components()).take_while(|(x, y)| x == y).count()
}

/// `KEYSTORE/enclaves/<enclave>`: where a participant of that enclave reads its files.
pub fn enclave_dir(keystore: &Path, enclave: &str) -> PathBuf {
    keystore.join("enclaves").join(enclave.trim_start_matches('/'))
}

/// Which of [`ENCLAVE_FILES`] `dir` lacks (or cannot read).
pub fn missing_enclave_files(dir: &Path) -> Vec<&'static str> {
    ENCLAVE_FILES.iter().copied().filter(|f| std::fs::File::open(dir.join(f)).is_err()).collect()
}

fn check_enclave_name(enclave: &str) -> Result<(), KeystoreError> {
    let parts: Vec<&str> = enclave.strip_prefix('/').unwrap_or("").split('/').collect();
    let ok = enclave.starts_with('/') && parts.iter().all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
    if ok {
        Ok(())
    } else {
        Err(KeystoreError::BadEnclaveName(enclave.to_string()))
    }
}

pub struct Keystore {
    root: PathBuf,
    ca: Identity,
}

impl Keystore {
    fn ca_paths(root: &Path) -> (PathBuf, PathBuf) {
        (root.join("public/ca.cert.pem"), root.join("private/ca.key.pem"))
    }

    /// A new keystore in `root` (created if needed): the CA and the signed governance.
    pub fn create(root: &Path) -> Result<Self, KeystoreError> {
        let (cert_path, key_path) = Self::ca_paths(root);
        if cert_path.exists() {
            return Err(KeystoreError::Exists(root.to_path_buf()));
        }
        for d in ["public", "private", "enclaves"] {
            std::fs::create_dir_all(root.join(d)).map_err(io(&root.join(d)))?;
        }
        let ca = identity::new_authority("sros2CA").map_err(crypto("making the CA"))?;
        write(&cert_path, &ca.cert.to_pem().map_err(crypto("writing the CA certificate"))?)?;
        write(&key_path, &ca.key.private_key_to_pem_pkcs8().map_err(crypto("writing the CA key"))?)?;
        std::fs::set_permissions(&key_path, std::os::unix::fs::PermissionsExt::from_mode(0o600)).map_err(io(&key_path))?;
        for role in ["identity_ca", "permissions_ca"] {
            link(&cert_path, &root.join(format!("public/{role}.cert.pem")))?;
            link(&key_path, &root.join(format!("private/{role}.key.pem")))?;
        }
        let keystore = Self { root: root.to_path_buf(), ca };
        let governance = permissions::governance();
        write(&root.join("enclaves/governance.xml"), governance.as_bytes())?;
        write(&root.join("enclaves/governance.p7s"), &keystore.sign(governance.as_bytes())?)?;
        Ok(keystore)
    }

    /// An existing keystore (its CA key is needed to make enclaves).
    pub fn open(root: &Path) -> Result<Self, KeystoreError> {
        let (cert_path, key_path) = Self::ca_paths(root);
        let (Ok(cert), Ok(key)) = (std::fs::read(&cert_path), std::fs::read(&key_path)) else {
            return Err(KeystoreError::NotAKeystore(root.to_path_buf()));
        };
        let cert = X509::from_pem(&cert).map_err(crypto("reading public/ca.cert.pem"))?;
        let key = PKey::private_key_from_pem(&key).map_err(crypto("reading private/ca.key.pem"))?;
        Ok(Self { root: root.to_path_buf(), ca: Identity { key, cert } })
    }

    pub fn ca_certificate(&self) -> &X509 {
        &self.ca.cert
    }

    fn sign(&self, document: &[u8]) -> Result<Vec<u8>, KeystoreError> {
        signed_document::sign(document, &self.ca).map_err(crypto("signing with S/MIME"))
    }

    /// The enclave `enclave` (e.g. `/playfusion`): a new identity and key, and permissions for exactly
    /// `grant`, replacing any earlier ones. Returns its directory.
    pub fn create_enclave(&self, enclave: &str, grant: &Grant) -> Result<PathBuf, KeystoreError> {
        check_enclave_name(enclave)?;
        let dir = enclave_dir(&self.root, enclave);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let id = identity::new_enclave_identity(enclave, &self.ca).map_err(crypto("making the enclave's identity"))?;
        write(&dir.join("cert.pem"), &id.cert.to_pem().map_err(crypto("writing cert.pem"))?)?;
        let key_path = dir.join("key.pem");
        write(&key_path, &id.key.private_key_to_pem_pkcs8().map_err(crypto("writing key.pem"))?)?;
        std::fs::set_permissions(&key_path, std::os::unix::fs::PermissionsExt::from_mode(0o600)).map_err(io(&key_path))?;
        let document = permissions::document(enclave, &identity::subject_name(enclave), grant, VALIDITY_DAYS);
        write(&dir.join("permissions.xml"), document.as_bytes())?;
        write(&dir.join("permissions.p7s"), &self.sign(document.as_bytes())?)?;
        link(&self.root.join("enclaves/governance.p7s"), &dir.join("governance.p7s"))?;
        link(&self.root.join("public/identity_ca.cert.pem"), &dir.join("identity_ca.cert.pem"))?;
        link(&self.root.join("public/permissions_ca.cert.pem"), &dir.join("permissions_ca.cert.pem"))?;
        Ok(dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_enclave_holds_every_file_and_its_documents_verify_against_the_ca() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = Keystore::create(tmp.path()).unwrap();
        let grant = Grant { publish: vec!["rt/a".into()], subscribe: vec!["rt/b".into()] };
        let dir = ks.create_enclave("/lab/playfusion", &grant).unwrap();
        assert_eq!(dir, tmp.path().join("enclaves/lab/playfusion"));
        assert!(missing_enclave_files(&dir).is_empty(), "{:?}", missing_enclave_files(&dir));
        let doc = signed_document::verify(&std::fs::read(dir.join("permissions.p7s")).unwrap(), ks.ca_certificate()).unwrap();
        let text = String::from_utf8(doc).unwrap().replace("\r\n", "\n");
        assert!(text.contains("<subject_name>CN=/lab/playfusion</subject_name>") && text.contains("<topic>rt/a</topic>"));
        assert!(signed_document::verify(&std::fs::read(dir.join("governance.p7s")).unwrap(), ks.ca_certificate()).is_ok());
        // A second keystore's CA does not vouch for this one's documents.
        let other = Keystore::create(&tmp.path().join("other")).unwrap();
        let err = signed_document::verify(&std::fs::read(dir.join("permissions.p7s")).unwrap(), other.ca_certificate());
        assert!(err.unwrap_err().contains("does not verify"));
        assert!(matches!(Keystore::create(tmp.path()), Err(KeystoreError::Exists(_))));
    }

    #[test]
    fn enclave_names_are_absolute_ros_names() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = Keystore::create(tmp.path()).unwrap();
        for bad in ["playfusion", "/", "/a//b", "/a b", "/../x"] {
            assert!(matches!(ks.create_enclave(bad, &Grant::default()), Err(KeystoreError::BadEnclaveName(_))), "{bad}");
        }
        assert!(matches!(Keystore::open(&tmp.path().join("nothing")), Err(KeystoreError::NotAKeystore(_))));
    }
}
