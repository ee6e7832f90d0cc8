//! An enclave checked offline, as a DDS participant will check it at start-up: the identity certificate
//! against the identity CA and its dates, the key against the certificate, both signed documents against
//! the permissions CA, and the permissions' subject against the certificate's. What the permissions grant
//! comes back for a person to read.

use super::keystore::missing_enclave_files;
use super::signed_document;
use openssl::asn1::Asn1Time;
use openssl::nid::Nid;
use openssl::pkey::PKey;
use openssl::x509::X509;
use std::path::Path;

#[derive(Debug, Default)]
pub struct EnclaveReport {
    /// The certificate's subject, e.g. `CN=/playfusion`.
    pub subject: String,
    pub not_after: String,
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
    /// What a participant would refuse, each with what to do; empty when the enclave is usable.
    pub problems: Vec<String>,
}

fn read(dir: &Path, file: &str) -> Result<Vec<u8>, String> {
    std::fs::read(dir.join(file)).map_err(|e| format!("{file}: {e}"))
}

fn certificate(dir: &Path, file: &str) -> Result<X509, String> {
    X509::from_pem(&read(dir, file)?).map_err(|e| format!("{file} is not a PEM certificate: {e}"))
}

fn common_name(cert: &X509) -> String {
    cert.subject_name().entries_by_nid(Nid::COMMONNAME).next().and_then(|e| e.data().to_string().ok()).unwrap_or_default()
}

/// The topics of each `<publish>` and `<subscribe>` of the permissions document.
fn granted(document: &str) -> Result<(String, Vec<String>, Vec<String>), String> {
    let xml = roxmltree::Document::parse(document).map_err(|e| format!("permissions.xml inside permissions.p7s: {e}"))?;
    let topics = |tag: &str| -> Vec<String> {
        xml.descendants()
            .filter(|n| n.has_tag_name(tag))
            .flat_map(|n| {
                n.descendants().filter(|t| t.has_tag_name("topic")).filter_map(|t| t.text()).map(String::from).collect::<Vec<_>>()
            })
            .collect()
    };
    let subject = xml.descendants().find(|n| n.has_tag_name("subject_name")).and_then(|n| n.text()).unwrap_or("").trim().to_string();
    Ok((subject, topics("publish"), topics("subscribe")))
}

pub fn check_enclave(dir: &Path) -> EnclaveReport {
    let mut report = EnclaveReport::default();
    let missing = missing_enclave_files(dir);
    if !missing.is_empty() {
        report.problems.push(format!("{} lacks {}: make it with `playfusion security create-enclave`", dir.display(), missing.join(", ")));
        return report;
    }
    if let Err(e) = check_files(dir, &mut report) {
        report.problems.push(e);
    }
    report
}

fn check_files(dir: &Path, report: &mut EnclaveReport) -> Result<(), String> {
    let remake = "make the enclave again with `playfusion security create-enclave`";
    let (identity_ca, cert) = (certificate(dir, "identity_ca.cert.pem")?, certificate(dir, "cert.pem")?);
    report.subject = format!("CN={}", common_name(&cert));
    report.not_after = cert.not_after().to_string();
    let ca_key = identity_ca.public_key().map_err(|e| format!("identity_ca.cert.pem: {e}"))?;
    if !cert.verify(&ca_key).unwrap_or(false) {
        report.problems.push(format!("cert.pem is not signed by identity_ca.cert.pem: {remake} from this keystore"));
    }
    let now = Asn1Time::days_from_now(0).map_err(|e| e.to_string())?;
    if cert.not_after() < now || cert.not_before() > now {
        report.problems.push(format!("cert.pem is valid from {} to {}, not now: {remake}", cert.not_before(), cert.not_after()));
    }
    let key = PKey::private_key_from_pem(&read(dir, "key.pem")?).map_err(|e| format!("key.pem is not a PEM private key: {e}"))?;
    if !cert.public_key().is_ok_and(|p| p.public_eq(&key)) {
        report.problems.push(format!("key.pem is not the key of cert.pem: {remake}"));
    }
    let permissions_ca = certificate(dir, "permissions_ca.cert.pem")?;
    if let Err(e) = signed_document::verify(&read(dir, "governance.p7s")?, &permissions_ca) {
        report.problems.push(format!("governance.p7s: {e}: sign it with the permissions CA of this keystore"));
    }
    match signed_document::verify(&read(dir, "permissions.p7s")?, &permissions_ca) {
        Err(e) => report.problems.push(format!("permissions.p7s: {e}: {remake}")),
        Ok(document) => {
            let (subject, publish, subscribe) = granted(&String::from_utf8_lossy(&document))?;
            if subject != report.subject {
                report.problems.push(format!("permissions.p7s grants {subject:?}, but cert.pem is {:?}: {remake}", report.subject));
            }
            (report.publish, report.subscribe) = (publish, subscribe);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::security::{Grant, Keystore};

    #[test]
    fn a_fresh_enclave_passes_and_each_kind_of_damage_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = Keystore::create(tmp.path()).unwrap();
        let grant = Grant { publish: vec!["rt/a".into()], subscribe: vec!["rt/b".into(), "rt/c".into()] };
        let a = ks.create_enclave("/a", &grant).unwrap();
        let b = ks.create_enclave("/b", &Grant::default()).unwrap();
        let report = check_enclave(&a);
        assert!(report.problems.is_empty(), "{:?}", report.problems);
        assert_eq!((report.subject.as_str(), report.publish.len(), report.subscribe.len()), ("CN=/a", 1, 2));
        // Another enclave's key.
        std::fs::copy(b.join("key.pem"), a.join("key.pem")).unwrap();
        assert!(check_enclave(&a).problems.iter().any(|p| p.contains("key.pem is not the key of cert.pem")));
        // Another enclave's permissions: validly signed, for another subject.
        std::fs::copy(b.join("permissions.p7s"), a.join("permissions.p7s")).unwrap();
        assert!(check_enclave(&a).problems.iter().any(|p| p.contains("grants \"CN=/b\"")));
        // A signed document changed after signing.
        let text = std::fs::read_to_string(b.join("permissions.p7s")).unwrap().replace("CN=/b", "CN=/x");
        std::fs::write(b.join("permissions.p7s"), text).unwrap();
        assert!(check_enclave(&b).problems.iter().any(|p| p.contains("permissions.p7s") && p.contains("does not verify")));
        std::fs::remove_file(b.join("cert.pem")).unwrap();
        assert!(check_enclave(&b).problems[0].contains("lacks cert.pem"));
    }
}
