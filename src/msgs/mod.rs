//! ROS 2 messages as data: the message structs (`messages`), CDR decoding of raw samples (`cdr`) and the
//! conversions between messages and the policy's arrays (`convert`). Both the play-data importer
//! (`data`) and the node (`ros`) use them; this module depends on neither.

pub mod cdr;
pub mod convert;
pub mod messages;
