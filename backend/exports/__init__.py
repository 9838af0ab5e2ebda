"""Exports of results that leave the lab: a run's signals, a comparison's indices, a study's
cases, as MATLAB .mat, HDF5, CSV + JSON metadata in a .zip, or CSV (docs/exports.md).

`tables` gathers what is exported (columns, units, metadata) with short database sessions;
`formats` writes it. Routes run both in the bulk threads (`bulk.run_bulk`), never on the loop.
"""
