//! `eha history --unit U`: a unit's stored health reports, from the prognostics node's
//! `<prefix>/<unit>/health/history` queryable.

use crate::evaluate::Format;
use crate::nodes_cmd::{query_reply, runtime, ClientArgs};
use anyhow::{Context, Result};
use clap::Args;
use eha_proto::{keys, HealthReport, HistoryQuery};

/// Arguments of `eha history`.
#[derive(Debug, Args)]
pub struct HistoryArgs {
    /// Unit id.
    #[arg(long)]
    unit: String,
    /// Lowest check id.
    #[arg(long)]
    from_check: Option<u64>,
    /// Highest check id.
    #[arg(long)]
    to_check: Option<u64>,
    /// Earliest report time (RFC 3339, e.g. 2026-12-13T10:00:00Z).
    #[arg(long)]
    since: Option<String>,
    /// Latest report time (RFC 3339).
    #[arg(long)]
    until: Option<String>,
    /// Only the most recent N reports.
    #[arg(long)]
    last: Option<usize>,
    /// Reports per reply (the node pages its replies; every page is fetched).
    #[arg(long)]
    page: Option<usize>,
    /// Output format: a line per report, or the JSON array as served.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    #[command(flatten)]
    client: ClientArgs,
}

/// The report's remaining life in words: median, 90 % interval and driving fault, or why there is none.
pub fn rul_text(r: &HealthReport) -> String {
    match &r.rul {
        Some(l) => format!(
            "remaining life {:.0} flight cycles [{:.0}, {}] (90 %), driven by {}",
            l.cycles,
            l.low,
            l.high.map_or("beyond horizon".to_owned(), |h| format!("{h:.0}")),
            l.fault
        ),
        None => format!("remaining life: none ({})", r.rul_reason.as_deref().unwrap_or("")),
    }
}

/// One line of the history table.
pub fn line(r: &HealthReport) -> String {
    let life = if r.life > 0 { format!("  (life {} after maintenance)", r.life) } else { String::new() };
    format!("{}  {}{life}", crate::nodes_cmd::health_line(r), rul_text(r))
}

/// `eha history`.
pub fn run(args: HistoryArgs) -> Result<()> {
    keys::validate_id("--unit", &args.unit)?;
    // Validated here with the node's own parser, so a bad bound is reported before anything is sent.
    let q = HistoryQuery {
        from_check: args.from_check,
        to_check: args.to_check,
        since: args.since.clone(),
        until: args.until.clone(),
        last: args.last,
        limit: args.page,
    };
    let mut q = HistoryQuery::from_parameters(&q.to_parameters()).context("invalid history bounds")?;
    let key = keys::health_history(&args.client.prefix, &args.unit);
    runtime()?.block_on(async {
        let session = eha_nodes::open(args.client.zenoh.config()?).await?;
        // Every page, each asked for with the parameters the previous reply's `next` attachment gives.
        let mut reports: Vec<HealthReport> = Vec::new();
        loop {
            let params = q.to_parameters();
            let selector = if params.is_empty() { key.clone() } else { format!("{key}?{params}") };
            let (body, attachment) = query_reply(&session, &selector, None).await?;
            let page: Vec<HealthReport> =
                eha_proto::from_json(body.as_bytes()).context("the history reply is not a report array")?;
            reports.extend(page);
            let next = attachment
                .as_deref()
                .and_then(|a| a.strip_prefix(eha_proto::NEXT_PAGE_ATTACHMENT))
                .and_then(|a| a.strip_prefix('='));
            match next {
                Some(next) => q = HistoryQuery::from_parameters(next).context("the reply's next page")?,
                None => break,
            }
        }
        match args.format {
            Format::Json => println!("{}", String::from_utf8_lossy(&eha_proto::to_json(&reports))),
            Format::Text => {
                if reports.is_empty() {
                    println!("no stored report for {} matches", args.unit);
                }
                for r in &reports {
                    println!("{}", line(r));
                }
            }
        }
        Ok(())
    })
}
