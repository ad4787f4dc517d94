"""The CPU a record names: its model name and its core's numbers, since one model name may be
two cores ("AMD EPYC" was a Zen 2 on one machine and a Zen 3 on the next), and speed and float
results follow the core. A record is data: what is not what dmfbench writes is left out."""

from __future__ import annotations

from dmfbench.experiments.provenance import cpu_identity_of, cpu_label, names_core

ZEN2 = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 23
model\t\t: 49
model name\t: AMD EPYC
stepping\t: 0

processor\t: 1
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 143
"""


def test_the_core_is_read_from_the_first_processor() -> None:
    assert cpu_identity_of(ZEN2) == "AuthenticAMD family 23 model 49"
    assert cpu_identity_of(ZEN2.split("\n\n")[1]) == "GenuineIntel family 6 model 143"
    # An architecture whose /proc/cpuinfo numbers no family (aarch64 says "CPU part"): none.
    assert cpu_identity_of("processor\t: 0\nBogoMIPS\t: 50.00\nCPU part\t: 0xd0c\n") == ""
    assert cpu_identity_of("vendor_id : AuthenticAMD\ncpu family : x\nmodel : 1\n") == ""


def test_a_records_cpu_is_shown_with_its_core_where_it_names_one() -> None:
    zen2 = {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 23 model 49"}
    assert cpu_label(zen2) == "AMD EPYC (family 23 model 49: Zen 2)"
    zen3 = {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 25 model 1"}
    assert cpu_label(zen3) == "AMD EPYC (family 25 model 1: Zen 3)" != cpu_label(zen2)
    # A core the table does not name shows its numbers; no model name, the vendor's.
    assert cpu_label({"cpu": "X", "cpu_id": "GenuineIntel family 6 model 1"}) == \
        "X (family 6 model 1)"
    assert cpu_label({"cpu_id": "GenuineIntel family 6 model 143"}) == \
        "GenuineIntel family 6 model 143: Sapphire Rapids"
    # Records made before they carried the core: the model name alone.
    assert cpu_label({"cpu": "AMD EPYC"}) == "AMD EPYC"
    # Forged or broken fields are left out, never shown.
    assert cpu_label({"cpu": "AMD EPYC", "cpu_id": "family 23 model 49 | **x**"}) == "AMD EPYC"
    assert cpu_label({"cpu": 3, "cpu_id": ["x"]}) == ""
    assert cpu_label("AMD EPYC") == cpu_label(None) == ""


def test_whether_a_record_names_its_core() -> None:
    """The report's compute table warns where a CPU is shown by its model name alone."""
    assert names_core({"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 23 model 49"})
    assert not names_core({"cpu": "AMD EPYC"})
    assert not names_core({"cpu": "AMD EPYC", "cpu_id": "family 23 model 49 | **x**"})
    assert not names_core({"cpu_id": 23}) and not names_core("AuthenticAMD family 23 model 49")
