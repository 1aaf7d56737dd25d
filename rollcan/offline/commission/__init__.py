"""`rollcan commission`: a config's mapping checked against a recorded drive (analysis.commission),
and the corrected config (fix.fixed_text); docs/commission.md."""
