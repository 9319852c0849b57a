"""The day's report: ``lbl report BAG --out DIR`` writes one self-contained HTML page."""
