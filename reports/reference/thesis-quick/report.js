// locobench report: sortable tables and folding of the evidence. Vanilla JS, no network.
(function () {
  "use strict";
  function key(td) {
    var k = td.hasAttribute("data-sort") ? td.getAttribute("data-sort") : td.textContent.trim();
    var n = parseFloat(k);
    return { num: isFinite(n) && String(k).trim() !== "" ? n : null, text: String(k) };
  }
  function sortBy(table, col, th) {
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var asc = th.getAttribute("aria-sort") !== "ascending";
    var keys = rows.map(function (r) { return key(r.cells[col]); });
    var numeric = keys.every(function (k) { return k.num !== null || k.text === "" || k.text === "-"; });
    var order = rows.map(function (r, i) { return i; });
    order.sort(function (a, b) {
      var x = keys[a], y = keys[b], d;
      if (numeric) {
        var xn = x.num === null ? -Infinity : x.num, yn = y.num === null ? -Infinity : y.num;
        d = xn - yn;
      } else {
        d = x.text.localeCompare(y.text);
      }
      return (asc ? d : -d) || a - b;
    });
    order.forEach(function (i) { body.appendChild(rows[i]); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (c) { c.removeAttribute("aria-sort"); });
    th.setAttribute("aria-sort", asc ? "ascending" : "descending");
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
      th.title = "sort by this column";
      th.addEventListener("click", function () { sortBy(table, col, th); });
    });
  });
  document.querySelectorAll("button.fold").forEach(function (b) {
    b.addEventListener("click", function () {
      var open = b.getAttribute("data-open") === "true";
      document.querySelectorAll("details.claim-evidence").forEach(function (d) { d.open = open; });
    });
  });
  // a claim's row opens its evidence
  document.querySelectorAll("tr.claim").forEach(function (tr) {
    tr.addEventListener("dblclick", function () {
      var d = document.getElementById("evidence-" + tr.id.slice(4));
      if (d) { d.open = true; d.scrollIntoView(); }
    });
  });
}());
