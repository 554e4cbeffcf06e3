"""Report templates: the shipped ones load as package data, and ``--templates DIR`` of
``shakecli run`` / ``shakecli sweep`` replaces any of them by a file of the same name in DIR
(a company's header.html.j2: its name and wording on the report, the HTML and the PDF).

One cut-down paper case (tests/test_run_cli.py) is run once through the CLI, with one PDF.
"""
from __future__ import annotations

import time

import pytest
from test_run_cli import small_case_text
from test_sweep_map import KEYS, _table
from typer.testing import CliRunner

from shakecli.cli import app
from shakecli.report import render
from shakecli.report import sweep as S

runner = CliRunner()

MARKER = "tmpl-marker-7f3a"
COMPANY = "Acme Shaker Testing GmbH"
DEFAULT_KICKER = "shakecli qualification report"
HEADER = (f'<p class="kicker" id="{MARKER}">{COMPANY} — acceptance test</p>\n'
          '<h1><span class="running-name">{{ c.case_name }}</span></h1>\n'
          # the PDF's page footer names shakecli in report.css; a header may restyle it
          f'<style>@media print {{ @page {{ @bottom-right {{ content: "{COMPANY}"; }} }} }}</style>\n')


@pytest.fixture(scope="module")
def company(tmp_path_factory):
    d = tmp_path_factory.mktemp("company")
    (d / "header.html.j2").write_text(HEADER, encoding="utf-8")
    (d / "sweep_header.html.j2").write_text(f"<h1>{COMPANY}: sweep of {{{{ case_name }}}}</h1><p>{MARKER}</p>\n",
                                            encoding="utf-8")
    (d / "notes.txt").write_text("not a template: ignored\n")
    return d


@pytest.fixture(scope="module")
def case_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("case") / "tmpl.toml"
    p.write_text(small_case_text(name="tmpl"))
    return p


@pytest.fixture(scope="module")
def report(case_file, company, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    r = runner.invoke(app, ["run", str(case_file), "--out", str(out), "--format", "html,pdf", "--quiet",
                            "--templates", str(company)])
    assert r.exit_code == 0, r.output  # the small case passes its criteria (the templates do not change the verdict)
    return out / "tmpl"


def test_the_shipped_templates_load_through_the_package():
    names = render.environment().list_templates()
    for name in ("report.html.j2", "header.html.j2", "macros.html.j2", "index.html.j2", "report.css",
                 "sweep.html.j2", "sweep_header.html.j2"):
        assert name in names
    assert DEFAULT_KICKER in render.environment().get_template("header.html.j2").render(
        c={"case_name": "x", "description": ""})


def test_a_header_of_the_templates_folder_replaces_the_shipped_one(report):
    html = (report / "report.html").read_text(encoding="utf-8")
    assert MARKER in html and COMPANY in html
    assert f'<p class="kicker">{DEFAULT_KICKER}</p>' not in html
    assert '<span class="running-name">tmpl</span>' in html
    assert "Acceptance criteria" in html  # the rest of the report is the shipped one
    from pypdf import PdfReader

    text = " ".join(" ".join((page.extract_text() or "").split()) for page in PdfReader(str(report / "report.pdf")).pages)
    assert f"{COMPANY} — acceptance test".upper() in text  # the cover (its kicker style is upper case)
    assert text.count(COMPANY) > 2 and DEFAULT_KICKER.upper() not in text.upper()  # and every page's footer


def test_the_templates_folder_applies_to_its_command_only(report, company):
    # after the command, the shipped templates are back for the library and the next command
    assert render.templates_folder() is None
    assert DEFAULT_KICKER in render.environment().get_template("header.html.j2").render(
        c={"case_name": "x", "description": ""})
    assert MARKER in render.environment(company).get_template("header.html.j2").render(c={"case_name": "x"})


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_bad_templates_folder_is_exit_2_naming_the_option_and_path(command, case_file, tmp_path):
    extra = ["--vary", "supply=14MPa:21MPa:2"] if command == "sweep" else []
    a_file = tmp_path / "header.html.j2"
    a_file.write_text("x")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "header.html.j2").write_text("{% if %}\n")
    for bad, why in ((tmp_path / "missing", "does not exist"), (a_file, "is not a folder"),
                     (broken, "header.html.j2 line 1")):
        out = tmp_path / f"out-{command}"
        r = runner.invoke(app, [command, str(case_file), *extra, "--out", str(out), "--templates", str(bad)])
        assert r.exit_code == 2, r.output
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("shakecli: error: --templates: "), r.stderr
        assert str(bad) in lines[0] and why in lines[0], lines[0]
        assert not out.exists()


def test_the_sweep_page_takes_its_header_from_the_templates_folder(company, tmp_path):
    df, shape = _table()
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="swp",
                                 templates=company).read_text()
    assert f"<h1>{COMPANY}: sweep of swp</h1>" in page and MARKER in page
    assert "<h1>Sweep of swp</h1>" not in page
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="swp").read_text()
    assert "<h1>Sweep of swp</h1>" in page and MARKER not in page
    # use_templates (what --templates sets) applies until it is undone
    undo = render.use_templates(company)
    try:
        page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="swp").read_text()
    finally:
        undo()
    assert MARKER in page
    assert render.templates_folder() is None


# ---------------------------------------------------------------------------------------------
# a templates folder is data: sandboxed, and every error in it is the user's (exit 2), found
# before anything is simulated
# ---------------------------------------------------------------------------------------------
def _command(command, case_file, out, folder):
    extra = ["--vary", "supply=14MPa:21MPa:2"] if command == "sweep" else []
    return [command, str(case_file), *extra, "--out", str(out), "--templates", str(folder)]


#: each creates MARKFILE in a plain jinja2.Environment (what --templates rendered in before)
PAYLOADS = {
    "cycler-globals": "<p>x</p>\n{{ cycler.__init__.__globals__.os.popen('touch MARKFILE').read() }}\n",
    "str-mro": ("<p>x</p>\n{% for k in ''.__class__.__mro__[1].__subclasses__() %}{% if k.__name__ == '_wrap_close' %}"
                "{{ k.__init__.__globals__['system']('touch MARKFILE') }}{% endif %}{% endfor %}\n"),
    "joiner-globals": "<p>x</p>\n{% set g = joiner.__init__.__globals__ %}{{ g.os.system('touch MARKFILE') }}\n",
}


@pytest.mark.parametrize("command", ["run", "sweep"])
@pytest.mark.parametrize("name", sorted(PAYLOADS))
def test_a_template_cannot_run_a_command(command, name, case_file, tmp_path):
    marker = tmp_path / "marker"
    folder = tmp_path / "evil"
    folder.mkdir()
    (folder / "header.html.j2").write_text(PAYLOADS[name].replace("MARKFILE", str(marker)))
    out = tmp_path / "out"
    t0 = time.perf_counter()
    r = runner.invoke(app, _command(command, case_file, out, folder))
    seconds = time.perf_counter() - t0
    assert not marker.exists()
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"shakecli: error: --templates: {folder / 'header.html.j2'} line 2: "), lines[0]
    assert "not allowed in a template (the sandbox)" in lines[0] and "unsafe" in lines[0]
    assert not out.exists() and seconds < 20  # refused before anything was simulated


BROKEN = {
    "division": ("<p>x</p>\n{{ 1/0 }}\n", 2, "ZeroDivisionError: division by zero"),
    "undefined": ("<p>x</p>\n\n{{ nope.x }}\n", 3, "'nope' is undefined"),
    "extends-itself": ("{% extends 'header.html.j2' %}\n", 1, "includes, extends or imports itself"),
    "include-absolute": ("<p>x</p>\n{% include '/etc/passwd' %}\n", 2, "names a file outside the templates folder"),
    "include-dotdot": ("{% include '../x' %}\n", 1, "names a file outside the templates folder"),
    "include-missing": ("{% include 'nothere.html.j2' %}\n", 1, "no template 'nothere.html.j2' in"),
    "in-a-fail-branch": ("<p>x</p>\n{% if c.verdict != 'PASS' %}{{ c.nope }}{% endif %}\n", 2, "no attribute 'nope'"),
    "dict-mutation": ("{% set d = {} %}\n{{ d.update(a=1) }}\n", 2, "not allowed in a template (the sandbox)"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_a_broken_template_is_exit_2_naming_its_file_and_line(name, case_file, tmp_path):
    text, line, why = BROKEN[name]
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "header.html.j2").write_text(text)
    (tmp_path / "x").write_text("outside\n")  # what '../x' would name
    out = tmp_path / "out"
    r = runner.invoke(app, _command("run", case_file, out, folder))
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"shakecli: error: --templates: {folder / 'header.html.j2'} line {line}: "), lines[0]
    assert why in lines[0] and "--out" not in lines[0], lines[0]
    assert not out.exists()


def test_a_broken_sweep_header_is_exit_2_for_the_sweep(case_file, tmp_path):
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "sweep_header.html.j2").write_text("<h1>{{ case_name }}</h1>\n{{ summary.nope }}\n")
    out = tmp_path / "out"
    r = runner.invoke(app, _command("sweep", case_file, out, folder))
    assert r.exit_code == 2, r.output
    assert f"--templates: {folder / 'sweep_header.html.j2'} line 2: " in r.stderr and "nope" in r.stderr
    assert not out.exists()


def test_the_shipped_templates_and_a_good_folder_pass_the_check(company, tmp_path):
    render.check_templates(tmp_path)  # an empty folder: the shipped templates render the samples
    render.check_templates(company)


def test_every_environment_is_the_sandbox_and_names_stay_inside(company):
    from jinja2.sandbox import ImmutableSandboxedEnvironment

    from shakecli.report.templating import TemplateOutside

    for env in (render.environment(), render.environment(company), S.environment(), S.environment(company)):
        assert isinstance(env, ImmutableSandboxedEnvironment)
        assert env.undefined.__name__ == "StrictUndefined" and env.autoescape
        for name in ("/etc/passwd", "../templates/report.html.j2", "a/../../x", "\\etc\\passwd"):
            with pytest.raises(TemplateOutside):
                env.get_template(name)
    assert render.environment().trim_blocks and not S.environment().trim_blocks  # whitespace as before
    # the user's folder comes first, then the shipped templates
    assert MARKER in render.environment(company).get_template("header.html.j2").render(c={"case_name": "x"})
    assert "Acceptance criteria" not in render.environment(company).get_template("macros.html.j2").render()


def test_the_sweep_sample_has_the_names_the_sweep_page_gets(tmp_path, monkeypatch):
    import jinja2

    from shakecli.report.templating import SWEEP_SAMPLE

    seen = {}
    real = jinja2.Template.render

    def spy(self, *args, **kwargs):
        if self.name == "sweep.html.j2":
            seen.update(kwargs)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(jinja2.Template, "render", spy)
    df, shape = _table()
    S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="swp")
    assert set(seen) == set(SWEEP_SAMPLE)


def test_a_template_error_the_samples_miss_is_still_exit_2_naming_the_template(tmp_path):
    # a branch only the case's results take: found after simulating, still the user's error
    case = tmp_path / "rig2.toml"
    case.write_text(small_case_text(name="rig2"))
    folder = tmp_path / "late"
    folder.mkdir()
    (folder / "header.html.j2").write_text("<p>x</p>\n{% if c.case_name == 'rig2' %}{{ c.nope }}{% endif %}\n")
    render.check_templates(folder)  # the samples do not take the branch
    out = tmp_path / "out"
    r = runner.invoke(app, ["run", str(case), "--out", str(out), "--format", "html", "--quiet", "--templates",
                            str(folder)])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("shakecli: error: --templates: "), r.stderr
    assert f"{folder.resolve() / 'header.html.j2'} line 2: " in lines[0] and "no attribute 'nope'" in lines[0]
    assert not (out / "rig2").exists()
    # in Python too; an error of the shipped templates stays jinja2's (a bug, not the user's)
    from shakecli.report.templating import TemplateInputError

    c = render.sample_content()
    c.case_name = "rig2"
    with pytest.raises(TemplateInputError, match="header.html.j2 line 2"):
        render.environment(folder).get_template("report.html.j2").render(c=c)
    import jinja2

    with pytest.raises(jinja2.UndefinedError):
        render.environment(folder).get_template("report.html.j2").render(c={})
