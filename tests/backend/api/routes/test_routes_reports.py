"""Reports (HTML self-contained, PDF) of a run, a comparison and a study, and a study's exports.

The PDFs are turned into page images with pdfium and looked at by the test (pages not blank,
figures drawn in colour, the Table-2 values and the provenance in the page text); the images
are kept under ``QFTLAB_REPORT_PNG`` when it is set, for a person to look at too."""

from __future__ import annotations

import io
import os
import re
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pypdfium2 as pdfium
from scipy.io import loadmat
from support.results import finished_run

from rt_engine.core.study import CaseRunner

API = "/api/v1"
STUDY = {"name": "alpha spread", "base": {"record": "elcentro", "duration": 0.5},
         "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]}],
         "random": {"samples": 2, "seed": 7,
                    "params": [{"param": "damper.alpha_a", "dist": "uniform", "pct": 20}]}}


def pages(pdf: bytes, name: str) -> list[tuple[np.ndarray, str]]:
    """(RGB image, text) of every page at 60 dpi."""
    doc = pdfium.PdfDocument(pdf)
    out = []
    keep = os.environ.get("QFTLAB_REPORT_PNG")
    for i, page in enumerate(doc):
        img = page.render(scale=60 / 72).to_pil().convert("RGB")
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            img.save(Path(keep) / f"{name}-p{i + 1}.png")
        out.append((np.asarray(img), page.get_textpage().get_text_range()))
    return out


def ink(img: np.ndarray) -> float:
    """Fraction of pixels that are not white."""
    return float((img.min(axis=2) < 235).mean())


def coloured(img: np.ndarray) -> float:
    """Fraction of pixels with a clear hue (plotted lines in the palette, not black text)."""
    return float((img.max(axis=2).astype(int) - img.min(axis=2) > 60).mean())


def test_run_pdf_pages_show_table2_figures_and_provenance(client, admin, finished, sim):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/report.pdf", headers=admin)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/pdf"
    assert f"run-{run_id}-elcentro-model-qft-report.pdf" in r.headers["content-disposition"]
    pp = pages(r.content, f"run-{run_id}")
    assert len(pp) >= 4                                 # facts + table + provenance, 3 figures
    text = " ".join(t for _, t in pp)
    for word in ("Table 2", "J1", "J6", "346.05", "Provenance", "abc123", "Law parameters", "model-qft"):
        assert word in text, word
    assert f"{sim.indices['J6']:.4g}" in text            # our value beside the paper's
    first, figs = pp[0][0], [img for img, _ in pp[1:]]
    assert 0.01 < ink(first) < 0.5
    for img in figs:                                    # each figure page really has curves on it
        assert ink(img) > 0.03 and coloured(img) > 0.005, (ink(img), coloured(img))
    assert any(t.count("Force-velocity") for _, t in pp) and any("Floor responses" in t for _, t in pp)


def test_run_html_is_self_contained(client, admin, finished, sim):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/report.html", headers=admin)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")
    page = r.text
    assert page.count("<svg") == 3 and "<path" in page
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)      # nothing fetched
    assert "<script" not in page
    assert "346.05" in page and "abc123" in page and "Force-displacement" in page


def test_comparison_reports(client, admin, engine_headers, engine_id, sim):
    a = finished_run(client, admin, engine_headers, engine_id, sim.signals, sim.indices)
    b = finished_run(client, admin, engine_headers, engine_id, sim.signals[:1500], {"J1": 0.9, "J6": 100.0},
                     controller="clipped-qft", state="aborted")
    r = client.get(f"{API}/runs/report.html?ids={a},{b}", headers=admin)
    assert r.status_code == 200, r.text
    assert f"#{a}" in r.text and f"#{b}" in r.text and "259.64" in r.text and "(partial)" in r.text
    assert r.text.count("<svg") == 2
    r = client.get(f"{API}/runs/report.pdf?ids={a},{b}", headers=admin)
    assert r.status_code == 200
    assert f"compare-runs-{a}-{b}-report.pdf" in r.headers["content-disposition"]
    pp = pages(r.content, f"compare-{a}-{b}")
    text = " ".join(t for _, t in pp)
    assert "346.05" in text and "259.64" in text and "Responses overlaid" in text
    assert all(ink(img) > 0.01 for img, _ in pp)


def _study_with_cases(client, operator, eng) -> tuple[int, list[dict]]:
    r = client.post(f"{API}/studies", headers=operator, json=STUDY)
    assert r.status_code == 201, r.text
    ans = client.post(f"{API}/engine/studies/claim", headers=eng, json={"runner": "r1"}).json()
    cr = CaseRunner(ans["spec"])
    res = [cr.run(i) for i in range(ans["n_cases"] if "n_cases" in ans else 4)]
    r = client.post(f"{API}/engine/studies/{ans['study_id']}/cases", headers=eng,
                    json={"runner": "r1", "results": res, "cases_per_s": 5.0})
    assert r.status_code == 200, r.text
    return ans["study_id"], res


def test_study_exports_and_report(client, operator, engine_headers):
    sid, res = _study_with_cases(client, operator, engine_headers)
    m = loadmat(io.BytesIO(client.get(f"{API}/studies/{sid}/export?format=mat", headers=operator).content),
                simplify_cells=True)
    np.testing.assert_array_equal(m["cases"]["index"], [c["index"] for c in res])
    np.testing.assert_allclose(m["cases"]["J3"], [c["indices"]["J3"] for c in res])
    assert list(m["cases"]["controller"]) == [c["varied"]["controller"] for c in res]
    assert m["units"]["J3"] == "cm" and m["meta"]["study"]["name"] == "alpha spread"
    r = client.get(f"{API}/studies/{sid}/export?format=h5", headers=operator)
    assert 'filename="study-' in r.headers["content-disposition"] and "-alpha-spread.h5" in r.headers[
        "content-disposition"]
    with h5py.File(io.BytesIO(r.content)) as h:
        np.testing.assert_allclose(h["cases/damper.alpha_a"][()],
                                   [c["varied"]["damper.alpha_a"] for c in res])
        assert h["cases/J6"].attrs["unit"] == "N"
    r = client.get(f"{API}/studies/{sid}/export?format=zip", headers=operator)
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert sorted(n.rsplit(".", 1)[1] for n in z.namelist()) == ["csv", "json"]
    r = client.get(f"{API}/studies/{sid}/report.pdf", headers=operator)
    assert r.status_code == 200, r.text
    pp = pages(r.content, f"study-{sid}")
    text = " ".join(t for _, t in pp)
    assert "alpha spread" in text and "median" in text and "J1" in text
    assert coloured(pp[-1][0]) > 0.005                   # the histograms
    html = client.get(f"{API}/studies/{sid}/report.html", headers=operator).text
    assert "<svg" in html and "alpha spread" in html
