"""Reports of a run, a comparison or a study, as self-contained HTML and as PDF (docs/exports.md)."""
