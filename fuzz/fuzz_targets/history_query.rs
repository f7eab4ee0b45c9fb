//! Selector parameters of a history query from any operator client: parsing never panics, and a parsed query's
//! parameters parse to it again (its next page's too).
#![no_main]

use eha_proto::HistoryQuery;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(s) = std::str::from_utf8(data) else { return };
    if let Ok(q) = HistoryQuery::from_parameters(s) {
        assert_eq!(HistoryQuery::from_parameters(&q.to_parameters()).as_ref(), Ok(&q), "from `{s}`");
        let _ = q.page_size();
        let last = q.to_check.unwrap_or(0).wrapping_sub(1);
        if let Some(next) = q.next_page(last) {
            assert_eq!(HistoryQuery::from_parameters(&next.to_parameters()).as_ref(), Ok(&next));
        }
    }
});
