"""Markdown table of score.py's JSON files: python table.py A.json B.json ..."""
import json, sys

ROWS = [("training: worst radius / <= 0.999 of 17", lambda s: f"{s['train_worst']:.5f} / {s['train_stable_0999']}"),
        ("training: altitude -1 km", lambda s: f"{s['train']['altitude -1 km']:.5f}"),
        ("training: altitude +1 km", lambda s: f"{s['train']['altitude +1 km']:.5f}"),
        ("held out: worst radius / stable", lambda s: f"{s['heldout_worst']:.5f} / {s['heldout_stable']} of {s['n_heldout']}"),
        ("held out: Mach +0.05 / -0.05", lambda s: f"{s['heldout']['Mach +0.05']:.5f} / {s['heldout']['Mach -0.05']:.5f}"),
        ("held out: ladder 378 modes", lambda s: f"{s['heldout']['ladder 378 modes']:.5f}"),
        ("held out: mesh 12x36 / 20x60", lambda s: f"{s['heldout']['mesh 12x36']:.5f} / {s['heldout']['mesh 20x60']:.5f}"),
        ("held out: 0.5 ms lag, nominal / worst wing", lambda s: " / ".join(f"{v:.5f}" for k, v in s['heldout'].items() if k.startswith('lag'))),
        ("held out: GS law under Jacobi timing", lambda s: " / ".join(f"{v:.5f}" for k, v in s['heldout'].items() if k.startswith('GS law')) or "-")]
BREAKS = ["electrode_1", "electrode_2", "all_electrodes", "actuation_1", "actuation_2", "actuation_all", "gyro"]


def main(files):
    S = [json.load(open(f)) for f in files]
    head = [f"{s['master']} {'shipped' if s['ctrl'] == 'shipped' else 'refined'}" for s in S]
    out = ["| figure | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(S)]
    for name, fn in ROWS:
        out.append(f"| {name} | " + " | ".join(fn(s) for s in S) + " |")
    for which in ("nominal 378-mode", "worst perturbed"):
        for b in BREAKS:
            cells = []
            for s in S:
                k = next(k for k in s["margins"] if k.startswith(which))
                v = s["margins"][k][b]
                cells.append(f"{v['dB']:.2f} dB / {v['deg']:.1f} deg ({v['alpha']:.3f})")
            tag = "in-sample (30-mode twin)" if which.startswith("nominal") else "held out"
            out.append(f"| margin {which}, {b} [{tag}] | " + " | ".join(cells) + " |")
    out.append("| margin: worst wing of the family | " + " | ".join(
        f"{s['family_margin_worst'][0]}, {s['family_margin_worst'][1]['break']} {s['family_margin_worst'][1]['dB']:.2f} dB / "
        f"{s['family_margin_worst'][1]['deg']:.1f} deg" for s in S) + " |")
    out.append("| roll-rate noise / command | " + " | ".join(f"{s['roll_rate_noise_of_command']:.4f}" for s in S) + " |")
    out.append("| manoeuvre: roll error after 2 s, modes after 1 s, peak V | " + " | ".join(
        f"{s['manoeuvre']['roll_error_after_2s']:.1e}, {max(s['manoeuvre']['modes_after_1s']):.1e}, {s['manoeuvre']['peak_voltage_V']:.0f} V"
        for s in S) + " |")
    print("\n".join(out))


if __name__ == "__main__":
    main(sys.argv[1:])
