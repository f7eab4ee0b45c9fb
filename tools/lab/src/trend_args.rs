//! What the diagnostics examples share: setting a `TrendConfig` field from a `FIELD=VALUE` argument.
use eha_rul::{ModelKind, TrendConfig};

/// Sets the `TrendConfig` field `k` from `v`; `models` takes `+`-separated names. Err when `k` is no trend field.
pub fn set_trend_field(cfg: &mut TrendConfig, k: &str, v: &str) -> Result<(), String> {
    if k == "models" {
        cfg.models = v
            .split('+')
            .map(|m| ModelKind::ALL.into_iter().find(|k| k.as_str() == m).ok_or_else(|| format!("unknown model `{m}`")))
            .collect::<Result<_, _>>()?;
        return Ok(());
    }
    let v: f64 = v.parse().map_err(|_| format!("{k}: `{v}` is not a number"))?;
    match k {
        "memory" => cfg.memory = v,
        "at_limit_high_quantile" => cfg.at_limit_high_quantile = v,
        "systematic_scale" => cfg.systematic_scale = v,
        "rate_prior_sd" => cfg.rate_prior_sd = v,
        "level_prior_sd" => cfg.level_prior_sd = v,
        "sigma_floor" => cfg.sigma_floor = v,
        "noise_shape" => cfg.noise_shape = v,
        "noise_scale" => cfg.noise_scale = v,
        "change_latest" => cfg.change_latest = v,
        "change_min_obs" => cfg.change_min_obs = v as usize,
        "change_grid" => cfg.change_grid = v as usize,
        "exp_grid" => cfg.exp_grid = v as usize,
        "exp_shape_max" => cfg.exp_shape_max = v,
        "rate_change_prior" => cfg.rate_change_prior = v,
        "error_correlation" => cfg.error_correlation = v,
        "error_correlation_length" => cfg.error_correlation_length = v,
        _ => return Err(format!("unknown field `{k}`")),
    }
    Ok(())
}
