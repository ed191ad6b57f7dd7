/* The interactive leaderboard (docs/results/leaderboard.md): filters and sorts the rows of board-data.js.
 *
 * window.UR3_BOARD = {rows, columns, filters, tasks} is written by docs/_scripts/results_pages.py from the stored
 * boards. Plain script, no library and no network: the page works from file:// too. An interval is
 * [value, low, high]; a sort puts the rows without a value last either way. A row's agent links to its card
 * (row.card, docs/_scripts/card_pages.py), "table" to its table on its results page (row.page, row.anchor).
 */
(function () {
  "use strict";
  var data = window.UR3_BOARD;
  var root = document.getElementById("ur3-board");
  if (!data || !root) {
    return;
  }
  var state = {filters: {}, sort: "median", ascending: true};

  function number(value) {
    if (value === null || value === undefined) {
      return "-";
    }
    if (value !== 0 && Math.abs(value) < 0.001) {
      return value.toExponential(2).replace(/\.?0+e/, "e");  // 2.13e-5, as RESULTS.md writes them
    }
    return Math.abs(value) >= 1000 ? String(Math.round(value)) : String(Number(value.toPrecision(3)));
  }

  function percent(value) {
    return value === null || value === undefined ? "-" : Math.round(value * 100) + "%";
  }

  function sortValue(row, key) {
    var value = row[key];
    if (Array.isArray(value)) {
      value = value[0];
    }
    return value === undefined ? null : value;
  }

  function element(tag, className, text) {
    var node = document.createElement(tag);
    if (className) {
      node.className = className;
    }
    if (text !== undefined) {
      node.textContent = text;
    }
    return node;
  }

  // A spec's text with break points after its commas, colons and equals signs (<wbr>), so that a long spec
  // wraps inside its cell instead of widening the table.
  function breakable(node, text) {
    text.split(/(?<=[,:=])(?=\S)/).forEach(function (piece, i) {
      if (i > 0) {
        node.appendChild(document.createElement("wbr"));
      }
      node.appendChild(document.createTextNode(piece));
    });
    return node;
  }

  function cell(row, column) {
    var td = element("td");
    var value = row[column.key];
    if (column.key === "agent") {
      // The agent's name opens its card; "table", under it beside its kind, its table on its results page.
      var link = breakable(element("a", "board-card"), row.agent);
      link.href = row.card || (row.page + ".html#" + row.anchor);
      td.appendChild(link);
      var kind = element("span", "kind", row.kind + " \u00b7 ");
      var table = element("a", "board-table-link", "table");
      table.href = row.page + ".html#" + row.anchor;
      kind.appendChild(table);
      td.appendChild(kind);
    } else if (column.type === "task") {
      td.textContent = data.tasks[value] || value;
      td.title = value;
      td.className = "nowrap";
    } else if (column.type === "interval" || column.type === "percent") {
      var show = column.type === "percent" ? percent : number;
      td.className = "num";
      if (!value) {
        td.textContent = "-";
      } else {
        td.appendChild(document.createTextNode(show(value[0])));
        if (value[1] !== null && value[1] !== undefined) {
          td.appendChild(element("span", "ci", "[" + show(value[1]) + ", " + show(value[2]) + "]"));
        }
      }
    } else if (column.type === "number") {
      td.className = "num";
      td.textContent = value === null || value === undefined ? "-" : String(Math.round(value));
    } else {
      td.textContent = value === null || value === undefined ? "-" : String(value);
      td.className = "nowrap";
    }
    return td;
  }

  function visibleRows() {
    var rows = data.rows.filter(function (row) {
      return data.filters.every(function (key) {
        return !state.filters[key] || row[key] === state.filters[key];
      });
    });
    var key = state.sort;
    var sign = state.ascending ? 1 : -1;
    return rows.sort(function (a, b) {
      var x = sortValue(a, key);
      var y = sortValue(b, key);
      if (x === null || y === null) {
        return (x === null) - (y === null);
      }
      return (typeof x === "string" ? x.localeCompare(y) : x - y) * sign;
    });
  }

  var controls = element("div", "board-filters");
  data.filters.forEach(function (key) {
    var label = element("label", "", key + " ");
    var select = element("select");
    select.name = key;
    select.appendChild(new Option("all", ""));
    var values = Array.from(new Set(data.rows.map(function (row) { return row[key]; }))).sort();
    values.forEach(function (value) {
      select.appendChild(new Option(key === "task" ? (data.tasks[value] || value) : value, value));
    });
    select.addEventListener("change", function () {
      state.filters[key] = select.value;
      render();
    });
    label.appendChild(select);
    controls.appendChild(label);
  });
  var count = element("p", "board-count");
  var table = element("table", "docutils board-table");
  var head = element("thead");
  var headRow = element("tr");
  data.columns.forEach(function (column) {
    var th = element("th");
    var button = element("button", "board-sort", column.label);
    button.type = "button";
    button.dataset.key = column.key;
    button.addEventListener("click", function () {
      state.ascending = state.sort === column.key ? !state.ascending : column.type !== "percent";
      state.sort = column.key;
      render();
    });
    th.appendChild(button);
    headRow.appendChild(th);
  });
  head.appendChild(headRow);
  table.appendChild(head);
  var body = element("tbody");
  table.appendChild(body);
  root.appendChild(controls);
  root.appendChild(count);
  var wrapper = element("div", "table-wrapper");
  wrapper.appendChild(table);
  root.appendChild(wrapper);

  function render() {
    var rows = visibleRows();
    body.textContent = "";
    rows.forEach(function (row) {
      var tr = element("tr");
      data.columns.forEach(function (column) {
        tr.appendChild(cell(row, column));
      });
      body.appendChild(tr);
    });
    Array.prototype.forEach.call(headRow.children, function (th, i) {
      var key = data.columns[i].key;
      th.setAttribute("aria-sort", key === state.sort ? (state.ascending ? "ascending" : "descending") : "none");
    });
    count.textContent = rows.length + " of " + data.rows.length + " rows";
  }

  render();
}());
