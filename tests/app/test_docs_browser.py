"""/docs in headless Chromium against a served app: Swagger UI reads the OpenAPI 3.1 document,
lists every operation, and "Try it out" → "Execute" with a route's worked example answers 200."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.app.browser import CHROMIUM, devtools, served_app

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)"
)

_SUMMARIES = (
    "Array.from(document.querySelectorAll('.opblock-summary'))"
    ".map(e => e.querySelector('.opblock-summary-method').innerText + ' '"
    " + e.querySelector('.opblock-summary-path').getAttribute('data-path'))"
)


def _click(selector: str) -> str:
    return f"(() => {{ const e = {selector}; if (!e) return false; e.click(); return true; }})()"


@pytest.fixture(scope="module")
def docs_page(tmp_path_factory: pytest.TempPathFactory):
    data = tmp_path_factory.mktemp("docs")
    with served_app(data) as base, devtools(data / "profile") as browser:
        browser.open(f"{base}/docs")
        browser.wait_for("document.querySelectorAll('.opblock').length > 0", what="operations")
        yield base, browser


def test_docs_list_every_operation(docs_page):
    base, browser = docs_page
    shown = set(browser.evaluate(_SUMMARIES))
    paths = json.loads(Path(__file__).resolve().parents[2].joinpath("openapi.json").read_text())
    expected = {f"{m.upper()} {p}" for p, ops in paths["paths"].items() for m in ops}
    assert "POST /v1/selections" in shown
    assert shown == expected
    text = browser.evaluate("document.body.innerText")
    assert "Unable to render this definition" not in text and "OAS 3.1" in text


def _block(method: str, path: str) -> str:
    """The operation's element, found by what the page shows (ids follow the operation ids)."""
    return (
        "Array.from(document.querySelectorAll('.opblock')).find(b =>"
        f" b.querySelector('.opblock-summary-method')?.innerText === '{method}' &&"
        f" b.querySelector('.opblock-summary-path')?.getAttribute('data-path') === '{path}')"
    )


@pytest.mark.parametrize(
    ("method", "path", "answer_key"),
    [("POST", "/v1/fk", '"frames"'), ("POST", "/v1/selections", '"selected"')],
)
def test_try_it_out_with_the_worked_example_answers_200(docs_page, method, path, answer_key):
    _, browser = docs_page
    block = f"({_block(method, path)})"
    assert browser.evaluate(_click(f"{block}?.querySelector('.opblock-summary-control')"))
    browser.wait_for(_click(f"{block}.querySelector('.try-out__btn')"), what="Try it out")
    body = browser.wait_for(
        f"{block}.querySelector('textarea.body-param__text')?.value", what="the request body"
    )
    assert json.loads(body)["robot_id"] == "seed"  # the worked example, not a generated sample
    browser.wait_for(_click(f"{block}.querySelector('button.execute')"), what="Execute")
    status = browser.wait_for(
        f"{block}.querySelector('.live-responses-table tr.response .response-col_status')"
        "?.innerText",
        what="the live response",
    )
    assert status.strip() == "200"
    answer = browser.wait_for(
        f"{block}.querySelector('.live-responses-table .microlight, "
        f".live-responses-table pre')?.innerText",
        what="the response body",
    )
    assert answer_key in answer
