"""Reading what training writes: sweep reports, W&B dashboards, attention studies."""
