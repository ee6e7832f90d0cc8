//! S/MIME signing of the governance and permissions documents: PKCS#7 detached signatures in a
//! `multipart/signed` message with a `text/plain` part, what `openssl smime -sign -text` writes and what
//! DDS Security's builtin access control reads (OMG DDS Security 1.1, 9.4.1.2.4).

use super::identity::Identity;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::stack::Stack;
use openssl::x509::store::X509StoreBuilder;
use openssl::x509::X509;

pub fn sign(document: &[u8], signer: &Identity) -> Result<Vec<u8>, openssl::error::ErrorStack> {
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let no_extra_certs: Stack<X509> = Stack::new()?;
    let p7 = Pkcs7::sign(&signer.cert, &signer.key, &no_extra_certs, document, flags)?;
    p7.to_smime(document, flags)
}

/// The document inside `smime` if `ca` signed it, else why not (OpenSSL's reason).
pub fn verify(smime: &[u8], ca: &X509) -> Result<Vec<u8>, String> {
    let (p7, content) = Pkcs7::from_smime(smime).map_err(|e| format!("not an S/MIME signed document: {e}"))?;
    let content = content.ok_or("no signed content (expected a detached multipart/signed document)")?;
    let mut store = X509StoreBuilder::new().map_err(|e| e.to_string())?;
    store.add_cert(ca.clone()).map_err(|e| e.to_string())?;
    let store = store.build();
    let mut out = Vec::new();
    let no_extra_certs: Stack<X509> = Stack::new().map_err(|e| e.to_string())?;
    p7.verify(&no_extra_certs, &store, Some(&content), Some(&mut out), Pkcs7Flags::TEXT)
        .map_err(|e| format!("the signature does not verify against the permissions CA: {e}"))?;
    Ok(out)
}
