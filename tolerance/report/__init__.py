"""Reports: layout only (methods are in docs/methods.md, numbers in the results files).

Formatting (:mod:`.formatting`), a context per report kind (:mod:`.accuracy`,
:mod:`.sensitivity`, :mod:`.validation`), figures (:mod:`.figures`), templates
(:mod:`.templates`, with the text limits of :mod:`.text_limits`) and rendering to HTML
and PDF (:mod:`.render`). It reads results folders (:mod:`tolerance.results`) and the
vocabulary; it never imports the analyses or the simulation. A folder may come from
someone else: the PDF renderer reads only the folder's own figures (:mod:`.url_fetcher`,
:mod:`.svg_safety`), names never become paths unmapped (:mod:`.folder_files`), and the
figure cache trusts only what this user signed (:mod:`.figure_cache`, :mod:`.user_key`).
"""
