//! A participant's permissions document (OMG DDS Security 1.1, 9.4.1.3): one grant for the enclave's
//! subject, allowing exactly the DDS topics it may publish and subscribe, on ROS's domain ids, and
//! denying everything else.

use chrono_free::utc_timestamp;

/// What one enclave may do, in DDS topic names (`rt/joint_states`, `rq/playfusion/get_parametersRequest`,
/// `ros_discovery_info`). A name may be a glob (`rq/playfusion/*Request`), as the specification allows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Grant {
    pub publish: Vec<String>,
    pub subscribe: Vec<String>,
}

/// ROS domain ids are 0-232 (the DDS port arithmetic); the governance and every grant hold on all.
const DOMAINS: &str = "<domains><id_range><min>0</min><max>232</max></id_range></domains>";

fn topics(names: &[String]) -> String {
    let mut sorted: Vec<&String> = names.iter().collect();
    sorted.sort();
    sorted.dedup();
    sorted.iter().map(|t| format!("          <topic>{}</topic>\n", xml_escape(t))).collect()
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// The document for `subject` (`CN=/playfusion`), valid from now for `days`.
pub fn document(enclave: &str, subject: &str, grant: &Grant, days: u32) -> String {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (not_before, not_after) = (utc_timestamp(now), utc_timestamp(now + u64::from(days) * 86_400));
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>{subject}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
      <allow_rule>
        {domains}
        <publish>
          <topics>
{publish}          </topics>
        </publish>
        <subscribe>
          <topics>
{subscribe}          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
        domains = DOMAINS,
        name = xml_escape(enclave),
        subject = xml_escape(subject),
        publish = topics(&grant.publish),
        subscribe = topics(&grant.subscribe),
    )
}

/// The domain's governance: no unauthenticated participants, discovery and liveliness encrypted, RTPS
/// messages signed, and read and write access controlled on every topic (OMG DDS Security 1.1,
/// 9.4.1.2), as SROS2's default. One difference: samples are encrypted whole at the submessage level
/// (`metadata_protection_kind ENCRYPT`, which covers the serialized data), not also payload by payload
/// (`data_protection_kind NONE`; SROS2 writes ENCRYPT), because RustDDS 0.15 cannot decode a
/// fragmented payload-encrypted sample: every camera frame over its fragment size would be lost.
pub fn governance() -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      {DOMAINS}
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>NONE</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    )
}

/// Seconds since 1970 as `YYYY-MM-DDTHH:MM:SS` (UTC), the form the XSD's dateTime takes.
mod chrono_free {
    pub fn utc_timestamp(secs: u64) -> String {
        let (days, rem) = (secs / 86_400, secs % 86_400);
        let (y, m, d) = civil_from_days(days as i64);
        format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
    }

    /// Howard Hinnant's days-to-civil algorithm (proleptic Gregorian calendar).
    fn civil_from_days(z: i64) -> (i64, u32, u32) {
        let z = z + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z.rem_euclid(146_097);
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
        (yoe + era * 400 + i64::from(m <= 2), m, d)
    }

    #[cfg(test)]
    #[test]
    fn dates_are_utc_calendar_dates() {
        assert_eq!(utc_timestamp(0), "1970-01-01T00:00:00");
        assert_eq!(utc_timestamp(951_782_400), "2000-02-29T00:00:00");
        assert_eq!(utc_timestamp(1_797_465_600 + 3_723), "2026-12-17T01:02:03");
    }
}
