"""`import jaxbed` sets JAX's 64-bit mode before JAX starts and nothing else: XLA_FLAGS stay the
user's, and `dir(jaxbed)` is the API. The command (`jaxbed.cli`) also turns on XLA:CPU's legacy
loop emitters, unless the user's XLA_FLAGS choose (docs/facts.md 'Kernel speed on XLA:CPU')."""

import os
import subprocess
import sys

import pytest

import jaxbed
from jaxbed.cli import LEGACY_EMITTERS

CODE = ("import os, jaxbed{extra}; print(os.environ.get('XLA_FLAGS', '<unset>')); "
        "print(os.environ['JAX_ENABLE_X64'])")


def _after(xla_flags: str | None, extra: str = "") -> tuple[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    out = subprocess.run([sys.executable, "-c", CODE.format(extra=extra)], env=env,
                         capture_output=True, text=True, check=True)
    flags, x64 = out.stdout.splitlines()
    return flags, x64


@pytest.mark.parametrize("given", [None, "--xla_force_host_platform_device_count=2"])
def test_import_sets_64_bit_mode_and_leaves_xla_flags_alone(given):
    assert _after(given) == (given or "<unset>", "1")


@pytest.mark.parametrize("given, expected", [
    (None, LEGACY_EMITTERS),
    ("--xla_force_host_platform_device_count=2",
     f"--xla_force_host_platform_device_count=2 {LEGACY_EMITTERS}"),
    ("--xla_cpu_use_fusion_emitters=true", "--xla_cpu_use_fusion_emitters=true"),  # the user's
])
def test_the_command_sets_the_legacy_emitters_unless_xla_flags_name_them(given, expected):
    assert _after(given, "; from jaxbed import cli; cli.use_legacy_emitters()") == (expected, "1")


def test_dir_shows_the_api_only():
    assert dir(jaxbed) == sorted({*jaxbed.__all__, "PRECISION", "__version__"})
    assert not {"os", "sys", "importlib"} & set(dir(jaxbed))


def _python(program: str) -> str:
    return subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                          check=True).stdout


def test_a_scene_is_read_without_jax_and_its_material_is_a_pytree_once_the_law_is_imported():
    """Reading and checking a scene imports no JAX; a Material made before JAX is imported
    becomes a pytree (7 leaves: `alpha` is None) when the contact law, the root of every
    compiled path, is imported."""
    out = _python(
        "import sys\n"
        "from jaxbed.scenes import load_scene\n"
        "material = load_scene('wilson2016').material\n"
        "print('JAX', 'jax' in sys.modules)\n"
        "import jax\n"
        "print('BEFORE', len(jax.tree_util.tree_leaves(material)))\n"
        "import jaxbed.contact.law\n"
        "print('AFTER', len(jax.tree_util.tree_leaves(material)))\n")
    assert out.split() == ["JAX", "False", "BEFORE", "1", "AFTER", "7"]


@pytest.mark.parametrize("program", [
    "import jax, jaxbed\nmaterial = jaxbed.Material()",  # made once JAX is imported
    "import jaxbed\nmaterial = jaxbed.Material()\nimport jax, jaxbed.collision",  # law imported
])
def test_a_material_is_a_pytree_wherever_jax_meets_it(program):
    out = _python(program + "\nprint(len(jax.tree_util.tree_leaves(material.replace("
                            "alpha=0.1))), jax.grad(lambda m: m.youngs_modulus * 2.0)("
                            "material).youngs_modulus)\n")
    assert out.split() == ["8", "2.0"]
