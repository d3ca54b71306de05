"""The Jinja2 environment every generated file is rendered with (C, headers, docs).

[[ ]] / [% %] / [# #] delimiters, so C braces never clash, and StrictUndefined, so a context key
a template expects but nobody provides is an error, not an empty string. Kept apart from
codegen.generate so the protocol description renders without importing casadi.
"""

from __future__ import annotations

import jinja2

from kappa.codegen.paths import TEMPLATES_DIR as TEMPLATE_DIR


def environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
        undefined=jinja2.StrictUndefined,
        variable_start_string="[[", variable_end_string="]]",
        block_start_string="[%", block_end_string="%]",
        comment_start_string="[#", comment_end_string="#]",
        trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True, autoescape=False,
    )
