"""The results store: the result row (store.row), its JSON codec (store.codec), the
on-disk layout of a results folder (store.layout), the files in it (store.files), the
writer of one scene's folder and the reader of a folder's rows (store.results), and the
shared-depth side file (store.shared_depth).

It sits below both the harness (bench/, which writes rows) and the reports (reports/,
which read them), so that the two share one row type and one layout without either
importing the other. It imports only metrics/ and geometry/ of ours.
"""
