//! X.509 identities as SROS2 makes them: an ECDSA P-256 key, SHA-256 signatures, a self-signed CA
//! (`CN=sros2CA`, `CA:true`) and per-enclave certificates whose subject is `CN=<enclave name>`, the
//! subject the enclave's permissions grant names.

use openssl::asn1::{Asn1Integer, Asn1Time};
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkey::{PKey, Private};
use openssl::x509::extension::{BasicConstraints, KeyUsage};
use openssl::x509::{X509Name, X509};

/// Certificates and grants last this long, as SROS2's (ten years).
pub const VALIDITY_DAYS: u32 = 3650;

pub struct Identity {
    pub key: PKey<Private>,
    pub cert: X509,
}

pub fn new_key() -> Result<PKey<Private>, openssl::error::ErrorStack> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1)?;
    PKey::from_ec_key(EcKey::generate(&group)?)
}

fn name(common_name: &str) -> Result<X509Name, openssl::error::ErrorStack> {
    let mut n = X509Name::builder()?;
    n.append_entry_by_nid(Nid::COMMONNAME, common_name)?;
    Ok(n.build())
}

fn serial() -> Result<Asn1Integer, openssl::error::ErrorStack> {
    let mut bn = BigNum::new()?;
    bn.rand(127, MsbOption::MAYBE_ZERO, false)?;
    bn.to_asn1_integer()
}

/// A certificate for `subject_cn`'s `key`, signed by `issuer` (None: self-signed, a CA).
fn certificate(subject_cn: &str, key: &PKey<Private>, issuer: Option<&Identity>) -> Result<X509, openssl::error::ErrorStack> {
    let subject = name(subject_cn)?;
    let mut b = X509::builder()?;
    b.set_version(2)?;
    let (serial, not_before, not_after) = (serial()?, Asn1Time::days_from_now(0)?, Asn1Time::days_from_now(VALIDITY_DAYS)?);
    b.set_serial_number(&serial)?;
    b.set_subject_name(&subject)?;
    b.set_issuer_name(issuer.map_or(&subject, |i| i.cert.subject_name()))?;
    b.set_pubkey(key)?;
    b.set_not_before(&not_before)?;
    b.set_not_after(&not_after)?;
    if issuer.is_none() {
        b.append_extension(BasicConstraints::new().critical().ca().pathlen(1).build()?)?;
        b.append_extension(KeyUsage::new().critical().key_cert_sign().crl_sign().digital_signature().build()?)?;
    } else {
        b.append_extension(BasicConstraints::new().critical().build()?)?;
    }
    b.sign(issuer.map_or(key, |i| &i.key), MessageDigest::sha256())?;
    Ok(b.build())
}

pub fn new_authority(common_name: &str) -> Result<Identity, openssl::error::ErrorStack> {
    let key = new_key()?;
    let cert = certificate(common_name, &key, None)?;
    Ok(Identity { key, cert })
}

/// An enclave's identity: subject `CN=<enclave>`, signed by the identity CA.
pub fn new_enclave_identity(enclave: &str, ca: &Identity) -> Result<Identity, openssl::error::ErrorStack> {
    let key = new_key()?;
    let cert = certificate(enclave, &key, Some(ca))?;
    Ok(Identity { key, cert })
}

/// `CN=<enclave>` as a permissions grant's `<subject_name>` writes it.
pub fn subject_name(enclave: &str) -> String {
    format!("CN={enclave}")
}
