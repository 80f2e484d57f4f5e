"""The package build compiles symgran's C once, at install, as optional extensions.

For each model that ships in ``generated/`` it builds ``generated/_<model>_lib`` (the generated
kernels, the fused implicit step and the CasADi externals in one library), and it builds the
CSV formatter ``symgran/native/_shortest_decimal``.  The texts come from
``symgran/native/sources.py``, the same that the run-time cache compiles, so a library
built here and one built into the cache hold the same code.  The libraries are loaded with ctypes
and casadi.external, not imported, so they export no Python module.  Each extension is optional:
an install without a C compiler succeeds, and symgran then runs on numpy and CasADi SX, said once.
Beside each library built is the sha256 of its bytes (``<library>.sha256``), which the loaders
check before dlopen: a truncated or replaced library is said and compiled again, never loaded.
"""
import importlib.util
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
# warnings only; -ffp-contract=off: no fused multiply-add where the target has one, so that a library
# computes the same bits whichever compiler built it (runtime.compile uses the same flags)
UNIX_FLAGS = ["-O3", "-ffp-contract=off"]


def _native_sources():
    spec = importlib.util.spec_from_file_location("_symgran_native_sources",
                                                  ROOT / "symgran" / "native" / "sources.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _texts():
    """{extension name: C text}: each shipped model's library and the CSV formatter."""
    ns = _native_sources()
    texts = {}
    for c_file in sorted((ROOT / "generated").glob("*_c.c")):
        model = c_file.name[:-len("_c.c")]
        numpy_module = c_file.with_name(f"{model}_numpy.py")
        texts[f"generated._{ns.model_library_stem(model)}"] = ns.model_library_text(
            model, c_file.read_text(), ns.parameter_count(numpy_module), ns.state_groups(numpy_module))
    texts[f"symgran.native._{ns.CSV_STEM}"] = ns.csv_formatter_text()
    return texts


class BuildLibraries(build_ext):
    """Writes each library's C text into the build folder before compiling it."""

    def build_extension(self, ext):
        text = _texts()[ext.name]
        source = Path(self.build_temp) / "symgran_c" / f"{ext.name.replace('.', '_')}.c"
        source.parent.mkdir(parents=True, exist_ok=True)
        if not source.exists() or source.read_text() != text:
            source.write_text(text)
        ext.sources = [str(source)]
        if self.compiler.compiler_type == "unix":
            ext.extra_compile_args = list(UNIX_FLAGS)
            ext.libraries = ["m"]
        super().build_extension(ext)
        # the built file (in build_lib: a wheel takes it with its record); not reached when an optional
        # extension fails to build, so no record ever vouches for bytes this build did not make
        _native_sources().write_record(Path(self.get_ext_fullpath(ext.name)))

    def copy_extensions_to_source(self):
        """An editable install copies each built library into the source tree: its record is of that copy."""
        super().copy_extensions_to_source()
        ns = _native_sources()
        for ext in self.extensions:
            built = Path(self.build_lib) / self.get_ext_filename(self.get_ext_fullname(ext.name))
            in_place = Path(self.get_ext_fullpath(ext.name))        # self.inplace is set here
            if built.is_file() and in_place.is_file():     # copied now (an older in-place file keeps its own)
                ns.write_record(in_place)

    def get_export_symbols(self, ext):
        return []            # C libraries, not Python modules: no PyInit_ to export


setup(
    ext_modules=[Extension(name, sources=[], optional=True) for name in _texts()],
    cmdclass={"build_ext": BuildLibraries},
)
