"""`import jaxbed` sets JAX's environment before JAX starts: 64-bit mode, and XLA:CPU's legacy
loop emitters unless the user's XLA_FLAGS choose (docs/facts.md 'Kernel speed on XLA:CPU')."""

import os
import subprocess
import sys

import pytest

LEGACY = "--xla_cpu_use_fusion_emitters=false"


def _after_import(xla_flags: str | None) -> tuple[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    code = "import os, jaxbed; print(os.environ['XLA_FLAGS']); print(os.environ['JAX_ENABLE_X64'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    flags, x64 = out.stdout.splitlines()
    return flags, x64


@pytest.mark.parametrize("given, expected", [
    (None, LEGACY),
    ("--xla_force_host_platform_device_count=2",
     f"--xla_force_host_platform_device_count=2 {LEGACY}"),
    ("--xla_cpu_use_fusion_emitters=true", "--xla_cpu_use_fusion_emitters=true"),  # the user's
])
def test_import_sets_the_legacy_emitters_unless_xla_flags_name_them(given, expected):
    assert _after_import(given) == (expected, "1")
