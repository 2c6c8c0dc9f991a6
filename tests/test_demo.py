"""lerobot-care-demo's on-screen table, from hand-made rows (the demo itself is a real sweep)."""

from test_metrics import cell, clean_cell

from lerobot_care.demo import comparison_table


def test_comparison_table_shows_both_methods_and_the_paired_difference():
    rows = []
    for method, k_clean, ks in (("vanilla_h15", 5, (0, 3, 6)), ("care", 6, (7, 4, 6))):
        rows += clean_cell("mw/0", k_clean, 10, method=method, suite="metaworld_demo", lengths=(15, 15))
        for s, k in enumerate(ks):
            rows += cell("mw/0", 15 * s, k, 10, method=method, suite="metaworld_demo", lengths=(15, 2), perturbed=(2,))
    table = comparison_table(rows, n_boot=200).splitlines()
    assert table[0].startswith("| method | clean SR | Bottom10%-SR (data loss)")
    van, care = table[2], table[3]
    assert van.startswith("| vanilla_h15 |  50.0 [") and "|   0.0 [" in van  # lowest of 3 steps: 0/10
    assert care.startswith("| care |  60.0 [") and "|  40.0 [" in care  # lowest: 4/10
    assert any(line.startswith("| Δ care − vanilla_h15, Bottom10%-SR (data_loss) |  40.0 [") for line in table)
    assert any(line.startswith("| Δ care − vanilla_h15, clean SR |  10.0 [") for line in table)
