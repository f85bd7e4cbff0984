"""Large calibration CSVs are read a line at a time (issue 11, point 9): memory stays near the file size."""

import tracemalloc

import numpy as np

from smatui.analysis.importers import read_calibration


def test_calibration_csv_memory_stays_near_the_file_size(tmp_path):
    n = 100_000
    path = tmp_path / "big.csv"
    t = np.arange(n) * 0.2
    rows = "\n".join(f"{a:.1f},{35 + (k % 500) * 0.2:.3f},{(k // 20) % 7 / 10:.2f}" for k, a in enumerate(t))
    path.write_text("t_s,temp_c,duty\n" + rows + "\n")
    size = path.stat().st_size
    tracemalloc.start()
    try:
        data = read_calibration(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(data.t_s) == n and data.duty[25] == 0.1
    # The whole-file reader held the text, a list of lines and Python floats: over 7x the file size.
    assert peak < 2.0 * size, f"peak {peak / size:.1f}x the file size"
