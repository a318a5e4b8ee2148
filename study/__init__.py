"""The paper's case study reproduced on the model, measured over many noise seeds, and extended.

`study.cases` simulates each case's clean response once and adds independent noise per seed,
`study.montecarlo` runs features and control charts over those realisations, `study.paper` holds the
numbers the paper reports, `study.beyond` compares features and charts at equal in-control ARL,
`study.runup` covers a speed run-up, `study.report` writes report.md, report.html, results.json and the
figures. `gearmon study` (services/tools/study.py) is the shell around `study.pipeline.main`.
"""
