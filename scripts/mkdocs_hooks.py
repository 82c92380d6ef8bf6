"""MkDocs hook (mkdocs.yml ``hooks:``): every page's figures rendered from docs/results/ as the site is built,
each marked when the code it came from has changed since it was measured (:mod:`edd_sim.results`)."""

from edd_sim import results


def on_page_markdown(markdown, page, config, files):
    return results.render_page(markdown, mark_stale=True)
