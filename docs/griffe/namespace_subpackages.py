"""Griffe extension of the API reference (mkdocs.yml): modules in a package folder without
``__init__.py``.

Python imports ``ngcryo/physics/*.py`` as the namespace subpackage ``ngcryo.physics``
(PEP 420); Griffe skips such folders inside a regular package. This extension visits their
modules statically, as Griffe visits any other module, so that ``::: ngcryo.physics.base``
and the like resolve.
"""

from __future__ import annotations

from pathlib import Path

import griffe


class NamespaceSubpackages(griffe.Extension):
    """Add the modules of ``__init__``-less subfolders of a top-level package."""

    def on_module_members(self, *, node, mod, agent, **kwargs) -> None:
        if mod.parent is not None or not isinstance(mod.filepath, Path):
            return
        if mod.filepath.name != "__init__.py":
            return
        for folder in sorted(p for p in mod.filepath.parent.iterdir() if p.is_dir()):
            if (folder / "__init__.py").exists() or folder.name in mod.members:
                continue
            files = sorted(folder.glob("*.py"))
            if not files or not folder.name.isidentifier():
                continue
            ns = griffe.Module(folder.name, filepath=[folder], parent=mod,
                               lines_collection=agent.lines_collection,
                               modules_collection=agent.modules_collection)
            mod.set_member(folder.name, ns)
            for file in files:
                code = file.read_text(encoding="utf-8")
                agent.lines_collection[file] = code.splitlines()
                sub = griffe.visit(file.stem, filepath=file, code=code, parent=ns,
                                   extensions=agent.extensions,
                                   docstring_parser=agent.docstring_parser,
                                   docstring_options=agent.docstring_options,
                                   lines_collection=agent.lines_collection,
                                   modules_collection=agent.modules_collection)
                ns.set_member(file.stem, sub)
