// Plan viewer: reads the form, sends POST /v1/plans (same origin), draws the answer as SVG.
// No dependencies, no build step. Everything shown comes from the request the page sent (the
// vehicle body, the keep-out zones, a straight roadway) and the plan the service answered (steps,
// swept region, metrics, and the corridor: centre line, edges and chainage ticks, curved or not).
"use strict";

(function () {
  const SVG_NS = "http://www.w3.org/2000/svg";
  const KEY_STORAGE = "roadheader.viewer.apiKey";

  // Form fields: input id (= query parameter), where it goes in the request, and its kind.
  // "number": required number; "optional": number or omitted when empty; "int"; "bool";
  // "json": a JSON value (an object or a list, `expect`) or omitted when empty.
  const FIELDS = [
    { id: "x_m", path: ["start", "x_m"], kind: "number" },
    { id: "y_m", path: ["start", "y_m"], kind: "number" },
    { id: "heading_deg", path: ["start", "heading_deg"], kind: "number" },
    { id: "head_may_cross_centre_line", path: ["requirements", "head_may_cross_centre_line"], kind: "bool" },
    { id: "constant_controls", path: ["requirements", "constant_controls"], kind: "bool" },
    { id: "max_steps", path: ["limits", "max_steps"], kind: "int" },
    { id: "final_along_min_m", path: ["requirements", "final_along_min_m"], kind: "optional" },
    { id: "final_along_max_m", path: ["requirements", "final_along_max_m"], kind: "optional" },
    { id: "roadway_x_m", path: ["roadway", "point", "x_m"], kind: "number" },
    { id: "roadway_y_m", path: ["roadway", "point", "y_m"], kind: "number" },
    { id: "roadway_heading_deg", path: ["roadway", "heading_deg"], kind: "number" },
    { id: "roadway_width_m", path: ["roadway", "width_m"], kind: "number" },
    { id: "vehicle_length_m", path: ["vehicle", "length_m"], kind: "number" },
    { id: "vehicle_width_m", path: ["vehicle", "width_m"], kind: "number" },
    { id: "vehicle_reference_from_front_m", path: ["vehicle", "reference_from_front_m"], kind: "number" },
    { id: "terminal_lateral_tol_m", path: ["requirements", "terminal_lateral_tol_m"], kind: "number" },
    { id: "terminal_heading_tol_deg", path: ["requirements", "terminal_heading_tol_deg"], kind: "number" },
    { id: "roadway_json", path: ["roadway"], kind: "json", expect: "object" },
    { id: "keep_out_json", path: ["keep_out"], kind: "json", expect: "array" },
  ];
  // Examples the buttons insert: the worked example's roadway, bending right 30 deg on a 30 m
  // radius 5 m ahead of the worked start, and a zone beside the bend's outer edge.
  const EXAMPLE_BEND = {
    centre_line: {
      start: { x_m: 2.0, y_m: -10.0 },
      heading_deg: 90.0,
      elements: [
        { kind: "line", length_m: 15.0 },
        { kind: "arc", length_m: 15.707963267948966, radius_m: 30.0, direction: "right" },
        { kind: "line", length_m: 40.0 },
      ],
    },
  };
  const EXAMPLE_ZONE = [
    { name: "old working", polygon: { type: "Polygon", coordinates: [[[-3.0, 9.0], [-1.2, 9.0], [-1.2, 14.0], [-3.0, 14.0], [-3.0, 9.0]]] } },
  ];
  const OTHER_PARAMS = ["planner", "orientation"];
  const BY_PATH = new Map(FIELDS.map((f) => [f.path.join("."), f]));

  // Formats shared by the table, the metrics and the tooltips (the browser test relies on them).
  const STEP_COLUMNS = [
    { key: (s) => String(s.index) },
    { key: (s) => (s.section === "follow_on" ? "follow-on" : s.section) },
    { key: (s) => fmt(s.v_m_per_step, 3) },
    { key: (s) => fmt(s.turn_deg_per_step, 2) },
    { key: (s) => fmt(s.pose.x_m, 3) },
    { key: (s) => fmt(s.pose.y_m, 3) },
    { key: (s) => fmt(s.pose.heading_deg, 2) },
    { key: (s) => fmt(s.wheel_speeds.left_rpm, 4) },
    { key: (s) => fmt(s.wheel_speeds.right_rpm, 4) },
  ];
  const METRICS = [
    { key: "derived_area_m2", label: "Derived area (swept outside the corridor)", digits: 3, unit: "m²", lead: true },
    { key: "swept_area_m2", label: "Swept area", digits: 3, unit: "m²" },
    { key: "overcut_left_m2", label: "Overcut left of the corridor", digits: 3, unit: "m²" },
    { key: "overcut_right_m2", label: "Overcut right of the corridor", digits: 3, unit: "m²" },
    { key: "transition_steps", label: "Transition steps", digits: 0, unit: "" },
    { key: "max_step_m", label: "Longest step", digits: 3, unit: "m" },
    { key: "final_lateral_error_m", label: "Final lateral error", digits: 4, unit: "m" },
    { key: "final_heading_error_deg", label: "Final heading error", digits: 3, unit: "°" },
    { key: "head_crossed_centre_line", label: "Head crossed the centre line", bool: true },
  ];

  const $ = (id) => document.getElementById(id);
  let last = null; // { request, plan } of the plan on show, for redraws

  /** x with `digits` decimals; never "-0.000". */
  function fmt(x, digits) {
    if (typeof x !== "number" || !Number.isFinite(x)) return "—";
    const s = x.toFixed(digits);
    return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s;
  }

  function el(tag, attrs, text) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function svg(tag, attrs, text) {
    const node = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, String(v));
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function setPath(obj, path, value) {
    let o = obj;
    for (const k of path.slice(0, -1)) o = o[k] = o[k] || {};
    o[path[path.length - 1]] = value;
  }

  // --- the form ----------------------------------------------------------------------------

  /** The request body and planner from the form, or client-side errors (empty numbers). */
  function readForm() {
    const body = {};
    const errors = [];
    for (const f of FIELDS) {
      const input = $(f.id);
      if (f.kind === "bool") {
        setPath(body, f.path, input.checked);
        continue;
      }
      const text = input.value.trim();
      if (f.kind === "json") {
        if (text !== "") readJson(f, text, body, errors);
        continue;
      }
      if (text === "") {
        if (f.kind !== "optional") errors.push({ field: f.path.join("."), message: "enter a number" });
        continue;
      }
      const value = Number(text);
      if (!Number.isFinite(value) || (f.kind === "int" && !Number.isInteger(value))) {
        const what = f.kind === "int" ? "a whole number" : "a number";
        errors.push({ field: f.path.join("."), message: `enter ${what}` });
        continue;
      }
      setPath(body, f.path, value);
    }
    return { body, planner: $("planner").value, errors };
  }

  /** A JSON field into the body: the roadway replaces the straight one (keeping the width field's
   *  value unless it has its own width_m), the zones are the request's keep_out. */
  function readJson(f, text, body, errors) {
    const field = f.path.join(".");
    let value;
    try {
      value = JSON.parse(text);
    } catch (err) {
      errors.push({ field, message: `not JSON: ${err.message}` });
      return;
    }
    const isList = Array.isArray(value);
    if ((f.expect === "array") !== isList || value === null || typeof value !== "object") {
      errors.push({ field, message: f.expect === "array" ? "enter a JSON list [...]" : "enter a JSON object {...}" });
      return;
    }
    if (f.id === "roadway_json") {
      const width = body.roadway ? body.roadway.width_m : undefined;
      body.roadway = width === undefined ? value : { width_m: width, ...value };
    } else {
      setPath(body, f.path, value);
    }
  }

  function prefill(params) {
    for (const f of FIELDS) {
      if (!params.has(f.id)) continue;
      const value = params.get(f.id);
      if (f.kind === "bool") $(f.id).checked = ["1", "true", "yes", "on"].includes(value.toLowerCase());
      else $(f.id).value = value;
    }
    for (const id of OTHER_PARAMS) {
      if (params.has(id)) {
        const select = $(id);
        const value = params.get(id);
        if ([...select.options].some((o) => o.value === value)) select.value = value;
      }
    }
  }

  /** The query string that reproduces the form (never the API key). */
  function formQuery() {
    const params = new URLSearchParams();
    for (const f of FIELDS) {
      const input = $(f.id);
      if (f.kind === "bool") params.set(f.id, input.checked ? "1" : "0");
      else if (input.value.trim() !== "") params.set(f.id, input.value.trim());
    }
    for (const id of OTHER_PARAMS) params.set(id, $(id).value);
    return params;
  }

  function clearFieldErrors() {
    for (const node of document.querySelectorAll(".field-error")) node.remove();
    for (const node of document.querySelectorAll("[aria-invalid]")) {
      node.removeAttribute("aria-invalid");
      node.removeAttribute("aria-errormessage");
    }
  }

  /** The form field of a request field path: its own input, or the JSON box it came from
   *  (roadway.centre_line.elements.2.radius_m, keep_out.0.polygon). */
  function fieldFor(field) {
    const own = BY_PATH.get(field);
    const jsonRoadway = $("roadway_json").value.trim() !== "";
    if (own && !(jsonRoadway && own.path[0] === "roadway" && own.id !== "roadway_width_m")) return own;
    if (field === "keep_out" || field.startsWith("keep_out.")) return BY_PATH.get("keep_out");
    if (field.startsWith("roadway.centre_line") || (jsonRoadway && field.startsWith("roadway."))) {
      return BY_PATH.get("roadway");
    }
    return own;
  }

  /** Marks the input of a request field path (start.x_m, limits.max_steps); true if found. */
  function markField(field, message) {
    const f = fieldFor(field);
    if (!f) return false;
    const input = $(f.id);
    const id = `${f.id}-error`;
    if (!$(id)) {
      const note = el("span", { id, class: "field-error" }, message);
      input.closest("label").appendChild(note);
    }
    input.setAttribute("aria-invalid", "true");
    input.setAttribute("aria-errormessage", id);
    revealInput(input);
    return true;
  }

  /** Opens the collapsed section an input is in. */
  function revealInput(input) {
    const details = input.closest("details");
    if (details) details.open = true;
  }

  // --- talking to the service ----------------------------------------------------------------

  function setState(state, message) {
    document.body.dataset.state = state;
    $("status").textContent = message || "";
    $("submit").disabled = state === "loading";
  }

  async function submitPlan() {
    clearFieldErrors();
    hideProblem();
    const { body, planner, errors } = readForm();
    const params = formQuery();
    history.replaceState(null, "", `?${params}`);
    const link = $("permalink");
    params.set("submit", "1");
    link.href = `?${params}`;
    link.hidden = false;
    if (errors.length) {
      errors.forEach((e) => markField(e.field, e.message));
      clearPlan("No plan: fix the marked fields.");
      setState("invalid", "Some fields need a value.");
      return;
    }
    const headers = { "Content-Type": "application/json", Accept: "application/json, application/problem+json" };
    const key = $("api_key").value.trim();
    if (key) headers["X-API-Key"] = key;
    try {
      if (key) sessionStorage.setItem(KEY_STORAGE, key);
      else sessionStorage.removeItem(KEY_STORAGE);
    } catch (_) { /* storage may be off */ }
    setState("loading", "Planning…");
    const t0 = performance.now();
    let response;
    try {
      response = await fetch(`v1/plans?planner=${encodeURIComponent(planner)}`, {
        method: "POST",
        headers,
        body: JSON.stringify(body),
        credentials: "same-origin",
      });
    } catch (err) {
      clearPlan("No plan: the service could not be reached.");
      showProblem({ title: "The service could not be reached", detail: String(err) });
      setState("error", "The service could not be reached.");
      return;
    }
    const text = await response.text();
    let data = null;
    try { data = JSON.parse(text); } catch (_) { /* not JSON: shown as text below */ }
    if (response.ok && data && Array.isArray(data.steps)) {
      const ms = Math.round(performance.now() - t0);
      last = { request: body, plan: data };
      render();
      setState("plan", `Answered in ${ms} ms: ${data.steps.length} steps, derived area ${fmt(data.metrics.derived_area_m2, 3)} m².`);
      return;
    }
    const infeasible = data && typeof data.type === "string" && data.type.endsWith("/plan-infeasible");
    clearPlan("No plan: see the problem above.", infeasible ? body : null);
    if (data && typeof data === "object" && data.title) {
      showProblem(data);
      setState("problem", `${data.title} (HTTP ${response.status}).`);
    } else {
      showProblem({ title: `HTTP ${response.status} ${response.statusText}`, status: response.status, detail: text.slice(0, 500) });
      setState("error", `The service answered HTTP ${response.status}.`);
    }
  }

  // --- problems ------------------------------------------------------------------------------

  function hideProblem() {
    const box = $("problem");
    box.hidden = true;
    box.replaceChildren();
  }

  /** An RFC 9457 problem, readably: title, detail, field errors, blocking requirements. */
  function showProblem(p) {
    const box = $("problem");
    box.replaceChildren();
    const kind = typeof p.type === "string" ? p.type.split("/").pop() : "";
    box.dataset.type = kind;
    box.appendChild(el("h2", {}, p.status ? `${p.title} · HTTP ${p.status}` : p.title));
    if (p.detail) box.appendChild(el("p", { class: "detail" }, p.detail));
    if (p.status === 401) {
      box.appendChild(el("p", {}, "Enter the service's API key under Access and plan again."));
      $("api_key").focus();
    }
    if (Array.isArray(p.errors) && p.errors.length) {
      box.appendChild(el("h3", {}, "Invalid fields"));
      const list = el("ul", { id: "problem-errors", class: "errors" });
      for (const e of p.errors) {
        const li = el("li");
        const f = fieldFor(e.field);
        if (f) {
          const go = el("a", { href: `#${f.id}` });
          go.appendChild(el("code", {}, e.field));
          go.addEventListener("click", (event) => {
            event.preventDefault();
            revealInput($(f.id));
            $(f.id).focus();
          });
          li.appendChild(go);
        } else {
          li.appendChild(el("code", {}, e.field));
        }
        li.appendChild(document.createTextNode(`: ${e.message}`));
        list.appendChild(li);
        markField(e.field, e.message);
      }
      box.appendChild(list);
    }
    if (Array.isArray(p.blocking) && p.blocking.length) {
      box.appendChild(el("h3", {}, "Blocking requirements and what would make a plan feasible"));
      const table = el("table", { id: "problem-blocking", class: "blocking" });
      const head = el("tr");
      for (const h of ["requirement", "now", "feasible from", "alone enough", "", ""]) head.appendChild(el("th", { scope: "col" }, h));
      table.appendChild(el("thead")).appendChild(head);
      const tbody = table.appendChild(el("tbody"));
      for (const r of p.blocking) {
        const tr = el("tr");
        tr.appendChild(el("td")).appendChild(el("code", {}, r.requirement));
        tr.appendChild(el("td", {}, relaxValue(r.current, r.unit)));
        tr.appendChild(el("td", {}, r.feasible_from === null || r.feasible_from === undefined ? "none found" : relaxValue(r.feasible_from, r.unit)));
        tr.appendChild(el("td", {}, r.alone ? "yes" : "with others"));
        tr.appendChild(el("td", { class: "message" }, r.message));
        const cell = tr.appendChild(el("td"));
        const button = relaxButton(r);
        if (button) cell.appendChild(button);
        tbody.appendChild(tr);
      }
      box.appendChild(table);
    }
    const meta = [];
    if (p.type) meta.push(`type ${p.type}`);
    if (p.request_id) meta.push(`request id ${p.request_id}`);
    if (meta.length) box.appendChild(el("p", { class: "meta" }, meta.join(" · ")));
    box.hidden = false;
  }

  function relaxValue(value, unit) {
    if (typeof value === "boolean") return value ? "yes" : "no";
    if (typeof value !== "number") return "—";
    return unit ? `${value} ${unit}` : String(value);
  }

  /** A button that puts a relaxation's feasible value into the form, if the form has it. */
  function relaxButton(r) {
    const f = BY_PATH.get(r.requirement);
    if (!f || f.kind === "json" || r.feasible_from === null || r.feasible_from === undefined) return null;
    const value = f.kind === "int" ? Math.ceil(r.feasible_from) : r.feasible_from;
    const label = f.kind === "bool" ? (value ? "Allow it" : "Forbid it") : `Use ${value}`;
    const button = el("button", { type: "button", class: "small" }, label);
    button.setAttribute("aria-label", `${label} for ${r.requirement}`);
    button.addEventListener("click", () => {
      const input = $(f.id);
      if (f.kind === "bool") input.checked = Boolean(value);
      else input.value = String(value);
      revealInput(input);
      input.focus();
      $("status").textContent = `${r.requirement} set to ${relaxValue(value, r.unit)}; press Plan.`;
    });
    return button;
  }

  // --- results -------------------------------------------------------------------------------

  /** No plan on show; with `request`, the drawing still shows the corridor and the start. */
  function clearPlan(message, request) {
    last = request ? { request, plan: null } : null;
    showEmptyResults(message);
    if (request) {
      drawPlan(request, null, $("orientation").value);
      $("request-summary").textContent = requestSummary(request, null);
    }
  }

  function showEmptyResults(message) {
    const root = $("plan-svg");
    root.replaceChildren(root.querySelector("title"), root.querySelector("desc"));
    root.setAttribute("viewBox", "0 0 1000 200");
    root.removeAttribute("data-plan-id");
    root.querySelector("desc").textContent = message;
    root.appendChild(svg("text", { x: 500, y: 100, "text-anchor": "middle", class: "placeholder" }, message));
    $("metrics").replaceChildren();
    $("metrics").hidden = true;
    $("metrics-empty").textContent = message;
    $("metrics-empty").hidden = false;
    $("steps-body").replaceChildren();
    $("request-summary").textContent = "";
    $("steps-caption").textContent = "Poses of P after each step (mine frame).";
    $("drawing-caption").textContent = "Plan over the corridor";
  }

  function render() {
    if (!last) return;
    const { request, plan } = last;
    if (!plan) {
      drawPlan(request, null, $("orientation").value);
      return;
    }
    drawPlan(request, plan, $("orientation").value);
    $("request-summary").textContent = requestSummary(request, plan);
    renderMetrics(plan, request);
    renderSteps(request, plan);
  }

  /** One line saying what was asked (it is printed, where the form is not). */
  function requestSummary(request, plan) {
    const st = request.start, q = request.requirements, r = request.roadway;
    const parts = [
      `Start x ${fmt(st.x_m, 3)} m, y ${fmt(st.y_m, 3)} m, heading ${fmt(st.heading_deg, 2)}°`,
      roadwaySummary(r),
      q.head_may_cross_centre_line ? "head may cross the centre line" : "head may not cross the centre line",
      q.constant_controls ? "constant controls" : "controls may vary",
      `at most ${request.limits.max_steps} steps`,
    ];
    if (q.final_along_min_m !== undefined) parts.push(`final along ≥ ${q.final_along_min_m} m`);
    if (q.final_along_max_m !== undefined) parts.push(`final along ≤ ${q.final_along_max_m} m`);
    const zones = request.keep_out || [];
    if (zones.length) parts.push(`keep out of ${zones.map((z) => z.name).join(", ")}`);
    if (plan) parts.push(`planner ${plan.planner}`);
    return parts.join(" · ");
  }

  function roadwaySummary(r) {
    const width = typeof r.width_m === "number" ? `${fmt(r.width_m, 2)} m wide` : "5 m wide";
    const c = r.centre_line;
    if (!c || typeof c !== "object" || !c.start || !Array.isArray(c.elements)) {
      const p = r.point || { x_m: 2, y_m: 0 };
      const h = typeof r.heading_deg === "number" ? r.heading_deg : 90;
      return `roadway through (${fmt(p.x_m, 2)}, ${fmt(p.y_m, 2)}) m at ${fmt(h, 1)}°, ${width}`;
    }
    const elements = c.elements.map((e) =>
      e && e.kind === "arc"
        ? `arc ${fmt(e.length_m, 2)} m on R ${fmt(e.radius_m, 1)} m ${e.direction}`
        : `line ${fmt(e && e.length_m, 2)} m`);
    return `roadway with bends from (${fmt(c.start.x_m, 2)}, ${fmt(c.start.y_m, 2)}) m at ` +
      `${fmt(c.heading_deg, 1)}°: ${elements.join(", ")}; ${width}`;
  }

  function metricItem(label, value, unit, attrs) {
    const div = el("div", attrs && attrs.lead ? { class: "lead" } : {});
    div.appendChild(el("dt", {}, label));
    const dd = el("dd", attrs && attrs.id ? { id: attrs.id } : {});
    if (attrs && attrs.raw !== undefined) dd.dataset.value = String(attrs.raw);
    dd.appendChild(el("span", { class: "num" }, value));
    if (unit) {
      dd.appendChild(document.createTextNode(" "));
      dd.appendChild(el("span", { class: "unit" }, unit));
    }
    div.appendChild(dd);
    return div;
  }

  function renderMetrics(plan, request) {
    const m = plan.metrics;
    const items = METRICS.map((d) =>
      d.bool
        ? metricItem(d.label, m[d.key] ? "yes" : "no", "", { id: `metric-${d.key}`, raw: m[d.key] })
        : metricItem(d.label, fmt(m[d.key], d.digits), d.unit, { id: `metric-${d.key}`, raw: m[d.key], lead: d.lead })
    );
    const clearance = m.keep_out_clearance_m;
    items.push(typeof clearance === "number"
      ? metricItem("Keep-out clearance (least distance of the cut to a zone)", fmt(clearance, 3), "m", { id: "metric-keep_out_clearance_m", raw: clearance })
      : metricItem("Keep-out clearance", (request.keep_out || []).length ? "not reported" : "no zones", "", { id: "metric-keep_out_clearance_m" }));
    const s = plan.solver;
    items.push(metricItem("Planner", plan.planner, "", { id: "metric-planner" }));
    items.push(metricItem("Solver", `${s.status}, ${s.iterations} iterations`, "", { id: "metric-solver" }));
    items.push(metricItem("Solve time", fmt(s.solve_time_ms, 1), "ms", { id: "metric-solve_time_ms", raw: s.solve_time_ms }));
    items.push(metricItem("Plan id", plan.plan_id, "", { id: "metric-plan_id" }));
    $("metrics").replaceChildren(...items);
    $("metrics").hidden = false;
    $("metrics-empty").hidden = true;
  }

  function renderSteps(request, plan) {
    const rows = plan.steps.map((s) => {
      const tr = el("tr", { "data-index": String(s.index), class: s.section === "follow_on" ? "follow-on" : "transition" });
      for (const c of STEP_COLUMNS) tr.appendChild(el("td", {}, c.key(s)));
      tr.addEventListener("mouseenter", () => highlightStep(s.index, true));
      tr.addEventListener("mouseleave", () => highlightStep(s.index, false));
      return tr;
    });
    $("steps-body").replaceChildren(...rows);
    const st = request.start;
    const n = plan.metrics.transition_steps;
    const follow = plan.steps.length - plan.steps.filter((s) => s.section === "transition").length;
    $("steps-caption").textContent =
      `Poses of P after each step (mine frame), from the start x ${fmt(st.x_m, 3)} m, ` +
      `y ${fmt(st.y_m, 3)} m, heading ${fmt(st.heading_deg, 2)}°: ${n} transition steps` +
      (follow ? ` and ${follow} follow-on steps.` : ".");
  }

  function highlightStep(index, on) {
    const dot = document.querySelector(`#plan-svg circle.step-dot[data-index="${index}"]`);
    if (dot) dot.classList.toggle("hot", on);
  }

  // --- the drawing ---------------------------------------------------------------------------

  const DENSIFY_M = 0.2; // longest piece of a straight edge drawn in the unrolled frame of a bend
  const ZONE_REACH_M = 5; // zone vertices this near the plan's stretch of corridor widen the view

  /** Mine frame <-> roadway frame (s along the centre line, d to its left), and the corridor.
   *
   * From the plan's answer when there is one (its centre line, straight or curved, as a polyline
   * from chainage_from_m), else from the request's straight roadway; null for a roadway with bends
   * without a plan (the page does not compute a centre line of its own). */
  function roadwayFrame(request, plan) {
    const half = request.roadway.width_m / 2;
    if (plan && plan.corridor) return polylineFrame(plan.corridor, half);
    const r = request.roadway;
    if (r.centre_line) return null;
    const h = (r.heading_deg * Math.PI) / 180;
    const dir = [Math.cos(h), Math.sin(h)];
    const nrm = [-Math.sin(h), Math.cos(h)];
    const p0 = [r.point.x_m, r.point.y_m];
    const toXY = ([s, d]) => [p0[0] + s * dir[0] + d * nrm[0], p0[1] + s * dir[1] + d * nrm[1]];
    const along = (lo, hi, d) => [toXY([lo, d]), toXY([hi, d])];
    return {
      half,
      curved: false,
      toSD: ([x, y]) => {
        const dx = x - p0[0], dy = y - p0[1];
        return [dx * dir[0] + dy * dir[1], dx * nrm[0] + dy * nrm[1]];
      },
      toXY,
      // a straight corridor is drawn far past the plot on both sides (the plot clips it)
      centre: (lo, hi) => along(lo, hi, 0),
      edges: (lo, hi) => [along(lo, hi, half), along(lo, hi, -half)],
      ticks: [],
    };
  }

  /** The frame of an answer's corridor: the projection onto its centre-line polyline (the nearest
   * chord; before the first and past the last vertex the end chords go on straight, as the
   * roadway does), chainage measured along the chords from chainage_from_m. */
  function polylineFrame(corridor, half) {
    const pts = corridor.centre_line.coordinates;
    const n = pts.length - 1;
    const cum = [corridor.chainage_from_m];
    const seg = [];
    for (let i = 0; i < n; i++) {
      const dx = pts[i + 1][0] - pts[i][0], dy = pts[i + 1][1] - pts[i][1];
      const len = Math.hypot(dx, dy);
      seg.push({ dx, dy, len });
      cum.push(cum[i] + len);
    }
    const toSD = ([x, y]) => {
      let best = null;
      for (let i = 0; i < n; i++) {
        const { dx, dy, len } = seg[i];
        const rx = x - pts[i][0], ry = y - pts[i][1];
        let t = (rx * dx + ry * dy) / (len * len);
        if (i > 0) t = Math.max(t, 0);
        if (i < n - 1) t = Math.min(t, 1);
        const ex = rx - t * dx, ey = ry - t * dy;
        const dist = Math.hypot(ex, ey);
        if (best === null || dist < best.dist) {
          const side = rx * dy - ry * dx > 0 ? -1 : 1;
          best = { dist, s: cum[i] + t * len, d: side * dist };
        }
      }
      return [best.s, best.d];
    };
    const toXY = ([s, d]) => {
      let i = 0;
      while (i < n - 1 && s > cum[i + 1]) i++;
      const { dx, dy, len } = seg[i];
      const t = (s - cum[i]) / len;
      return [pts[i][0] + t * dx - (d * dy) / len, pts[i][1] + t * dy + (d * dx) / len];
    };
    return {
      half,
      curved: n > 1,
      toSD,
      toXY,
      centre: () => pts,
      edges: () => [corridor.left_edge.coordinates, corridor.right_edge.coordinates],
      ticks: corridor.chainage_ticks,
    };
  }

  /** A ring with its edges cut into pieces of at most `step` metres (mine frame), so that it
   * keeps its shape when unrolled along a bend. */
  function densify(ring, step) {
    const out = [];
    for (let i = 0; i < ring.length; i++) {
      const a = ring[i], b = ring[(i + 1) % ring.length];
      out.push(a);
      if (i === ring.length - 1) break;
      const pieces = Math.ceil(Math.hypot(b[0] - a[0], b[1] - a[1]) / step);
      for (let j = 1; j < pieces; j++) out.push([a[0] + ((b[0] - a[0]) * j) / pieces, a[1] + ((b[1] - a[1]) * j) / pieces]);
    }
    return out;
  }

  /** The rings of a GeoJSON Polygon or MultiPolygon, as lists of [x, y]. */
  function rings(geometry) {
    if (!geometry) return [];
    if (geometry.type === "Polygon") return geometry.coordinates;
    if (geometry.type === "MultiPolygon") return geometry.coordinates.flat();
    return [];
  }

  /** The request's keep-out zones that can be drawn: name and exterior ring. */
  function zonesOf(request) {
    const zones = Array.isArray(request.keep_out) ? request.keep_out : [];
    return zones
      .filter((z) => z && z.polygon && Array.isArray(z.polygon.coordinates) && Array.isArray(z.polygon.coordinates[0]))
      .map((z) => ({ name: String(z.name), ring: z.polygon.coordinates[0] }));
  }

  function footprint(request, pose) {
    const v = request.vehicle;
    const h = (pose.heading_deg * Math.PI) / 180;
    const f = [Math.cos(h), Math.sin(h)];
    const l = [-Math.sin(h), Math.cos(h)];
    const a = v.reference_from_front_m, b = v.length_m - v.reference_from_front_m, w = v.width_m / 2;
    const at = (along, left) => [pose.x_m + along * f[0] + left * l[0], pose.y_m + along * f[1] + left * l[1]];
    return {
      corners: [at(a, w), at(a, -w), at(-b, -w), at(-b, w)],
      head: at(a, 0),
      rear: at(-b, 0),
    };
  }

  function niceStep(raw) {
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }

  function drawPlan(request, plan, orientation) {
    const frame = roadwayFrame(request, plan);
    const along = orientation === "roadway" && frame !== null;
    // view coordinates (u right, v up): roadway frame (s, d), unrolled on a bend, or the mine frame
    const toUV = along ? frame.toSD : (p) => p;
    const start = request.start;
    const startFoot = footprint(request, start);
    const steps = plan ? plan.steps : [];
    const poses = [[start.x_m, start.y_m], ...steps.map((s) => [s.pose.x_m, s.pose.y_m])];
    const heads = [startFoot.head, ...steps.map((s) => [s.head.x_m, s.head.y_m])];
    const rears = [startFoot.rear, ...steps.map((s) => [s.rear.x_m, s.rear.y_m])];
    // straight edges of polygons are curves once unrolled along a bend: drawn through more points
    const shaped = (ring) => (along && frame.curved ? densify(ring, DENSIFY_M) : ring);
    const swept = (plan ? rings(plan.swept_region) : []).map(shaped);
    const zones = zonesOf(request).map((z) => ({ ...z, ring: shaped(z.ring) }));

    // extent: everything drawn, and the corridor across the same stretch of roadway (without a
    // frame, the start and the zones)
    const data = [...poses, ...heads, ...rears, ...startFoot.corners, ...swept.flat()];
    let s0 = 0, s1 = 0;
    const extent = [...data];
    if (frame) {
      const sd = data.map(frame.toSD);
      s0 = Math.min(...sd.map((p) => p[0]));
      s1 = Math.max(...sd.map((p) => p[0]));
      for (let s = s0; ; s = Math.min(s + 1, s1)) {
        extent.push(frame.toXY([s, frame.half]), frame.toXY([s, -frame.half]));
        if (s >= s1) break;
      }
      // the zones near the plan (beside the corridor along its stretch), not every zone there is
      for (const p of zones.flatMap((z) => z.ring)) {
        const [s, d] = frame.toSD(p);
        if (s >= s0 - ZONE_REACH_M && s <= s1 + ZONE_REACH_M && Math.abs(d) <= frame.half + ZONE_REACH_M) extent.push(p);
      }
    } else {
      extent.push(...zones.flatMap((z) => z.ring));
    }
    const uv = extent.map(toUV);
    let u0 = Math.min(...uv.map((p) => p[0])), u1 = Math.max(...uv.map((p) => p[0]));
    let v0 = Math.min(...uv.map((p) => p[1])), v1 = Math.max(...uv.map((p) => p[1]));
    if (!plan && along) { // no plan: show a stretch of roadway ahead of the start
      u0 = Math.min(u0, -2); u1 = Math.max(u1, 12);
    }
    const margin = 0.04 * Math.max(u1 - u0, v1 - v0, 1);
    u0 -= margin; u1 += margin; v0 -= margin; v1 += margin;

    // scale: 1000 units wide, at most 640 high, the same scale on both axes
    const pad = { l: 64, r: 20, t: 18, b: 52 };
    const W = 1000, maxH = along ? 520 : 640;
    let k = (W - pad.l - pad.r) / (u1 - u0);
    if ((v1 - v0) * k + pad.t + pad.b > maxH) k = (maxH - pad.t - pad.b) / (v1 - v0);
    const plotW = (u1 - u0) * k, plotH = (v1 - v0) * k;
    const left = pad.l + (W - pad.l - pad.r - plotW) / 2;
    const H = plotH + pad.t + pad.b;
    const X = (u) => left + (u - u0) * k;
    const Y = (v) => pad.t + (v1 - v) * k;
    const pt = (p) => { const q = toUV(p); return `${X(q[0]).toFixed(2)},${Y(q[1]).toFixed(2)}`; };
    const line = (pts) => "M" + pts.map(pt).join("L");
    const ring = (pts) => line(pts) + "Z";

    const root = $("plan-svg");
    root.replaceChildren(root.querySelector("title"), root.querySelector("desc"));
    root.setAttribute("viewBox", `0 0 ${W} ${H.toFixed(0)}`);
    if (plan) root.dataset.planId = plan.plan_id;
    else root.removeAttribute("data-plan-id");
    const m = plan ? plan.metrics : null;
    const bends = Boolean(request.roadway.centre_line);
    const roadway = `${bends ? "roadway with bends" : "roadway"}, ${fmt(request.roadway.width_m, 2)} m wide`;
    const zoneText = zones.length ? `; keep-out zones: ${zones.map((z) => z.name).join(", ")}` : "";
    root.querySelector("desc").textContent = !m
      ? `No plan. The vehicle at its start, x ${fmt(start.x_m, 2)} m, y ${fmt(start.y_m, 2)} m, heading ` +
        `${fmt(start.heading_deg, 1)}°, beside a ${roadway}${zoneText}.`
      : `Path of P from x ${fmt(start.x_m, 2)} m, y ${fmt(start.y_m, 2)} m, heading ${fmt(start.heading_deg, 1)}° ` +
      `in ${m.transition_steps} transition steps onto the centre line of a ${roadway}; ` +
      `swept area ${fmt(m.swept_area_m2, 3)} m², of it ${fmt(m.derived_area_m2, 3)} m² outside the corridor (derived area)${zoneText}.`;

    const defs = root.appendChild(svg("defs"));
    const clipPlot = defs.appendChild(svg("clipPath", { id: "clip-plot" }));
    clipPlot.appendChild(svg("rect", { x: left, y: pad.t, width: plotW, height: plotH }));
    const big = 10 * (Math.abs(s0) + Math.abs(s1) + (u1 - u0) + (v1 - v0));
    let corridorD = null;
    if (frame) {
      const [leftEdge, rightEdge] = frame.edges(s0 - big, s1 + big);
      corridorD = ring([...leftEdge, ...rightEdge.slice().reverse()]);
      const clipCorr = defs.appendChild(svg("clipPath", { id: "clip-corridor" }));
      clipCorr.appendChild(svg("path", { d: corridorD }));
      const mask = defs.appendChild(svg("mask", { id: "mask-outside", maskUnits: "userSpaceOnUse", x: 0, y: 0, width: W, height: H }));
      mask.appendChild(svg("rect", { x: 0, y: 0, width: W, height: H, fill: "white" }));
      mask.appendChild(svg("path", { d: corridorD, fill: "black" }));
    }
    const hatch = defs.appendChild(svg("pattern", { id: "hatch-outside", patternUnits: "userSpaceOnUse", width: 8, height: 8, patternTransform: "rotate(45)" }));
    hatch.appendChild(svg("rect", { width: 8, height: 8, class: "hatch-bg" }));
    hatch.appendChild(svg("line", { x1: 0, y1: 0, x2: 0, y2: 8, class: "hatch-line" }));

    // grid and axes
    const grid = root.appendChild(svg("g", { class: "grid", "aria-hidden": "true" }));
    const step = niceStep(70 / k);
    for (let u = Math.ceil(u0 / step) * step; u <= u1; u += step) {
      grid.appendChild(svg("line", { x1: X(u), y1: pad.t, x2: X(u), y2: pad.t + plotH }));
      grid.appendChild(svg("text", { x: X(u), y: pad.t + plotH + 16, "text-anchor": "middle", class: "tick" }, fmt(u, step < 1 ? 1 : 0)));
    }
    for (let v = Math.ceil(v0 / step) * step; v <= v1; v += step) {
      grid.appendChild(svg("line", { x1: left, y1: Y(v), x2: left + plotW, y2: Y(v) }));
      grid.appendChild(svg("text", { x: left - 6, y: Y(v) + 4, "text-anchor": "end", class: "tick" }, fmt(v, step < 1 ? 1 : 0)));
    }
    grid.appendChild(svg("rect", { x: left, y: pad.t, width: plotW, height: plotH, class: "frame" }));
    const uLabel = along ? "s: chainage along the centre line [m]" : "x: east [m]";
    const vLabel = along ? "d: left of the centre line [m]" : "y: north [m]";
    grid.appendChild(svg("text", { x: left + plotW / 2, y: H - 12, "text-anchor": "middle", class: "axis" }, uLabel));
    grid.appendChild(svg("text", { x: 16, y: pad.t + plotH / 2, "text-anchor": "middle", class: "axis", transform: `rotate(-90 16 ${pad.t + plotH / 2})` }, vLabel));

    const plot = root.appendChild(svg("g", { "clip-path": "url(#clip-plot)" }));
    // the corridor, its edges, the centre line and the chainage every 5 m
    if (frame) {
      plot.appendChild(svg("path", { id: "corridor", d: corridorD, class: "corridor" }));
      const [leftEdge, rightEdge] = frame.edges(s0 - big, s1 + big);
      plot.appendChild(svg("path", { id: "corridor-left", d: line(leftEdge), class: "corridor-edge" }));
      plot.appendChild(svg("path", { id: "corridor-right", d: line(rightEdge), class: "corridor-edge" }));
      plot.appendChild(svg("path", { id: "centre-line", d: line(frame.centre(s0 - big, s1 + big)), class: "centre-line" }));
      const ticks = plot.appendChild(svg("g", { id: "chainage-ticks" }));
      for (const t of frame.ticks) {
        const h = (t.heading_deg * Math.PI) / 180;
        const nrm = [-Math.sin(h), Math.cos(h)];
        const at = (d) => [t.point.x_m + d * nrm[0], t.point.y_m + d * nrm[1]];
        ticks.appendChild(svg("path", { d: line([at(frame.half), at(-frame.half)]), class: "chainage-tick", "data-chainage": t.chainage_m }));
        const [x, y] = pt(at(-frame.half - 12 / k)).split(",").map(Number);
        ticks.appendChild(svg("text", { x, y: y + 4, "text-anchor": "middle", class: "chainage-label", "data-chainage": t.chainage_m }, `${fmt(t.chainage_m, 0)} m`));
      }
    }

    // the swept region: inside the corridor plain, outside it (the derived area) in warning colour
    if (m) {
      const sweptD = swept.map(ring).join("");
      plot.appendChild(svg("path", { id: "swept-inside", d: sweptD, class: "swept-inside", "clip-path": "url(#clip-corridor)", "fill-rule": "evenodd" }));
      plot.appendChild(svg("path", { id: "swept-outside", d: sweptD, class: "swept-outside", mask: "url(#mask-outside)", "fill-rule": "evenodd", fill: "url(#hatch-outside)" }));
      const outline = plot.appendChild(svg("path", { id: "swept-outline", d: sweptD, class: "swept-outline", "fill-rule": "evenodd" }));
      outline.appendChild(svg("title", {}, `swept region: ${fmt(m.swept_area_m2, 3)} m², derived area ${fmt(m.derived_area_m2, 3)} m²`));
    }

    // the keep-out zones, named
    const zoneGroup = plot.appendChild(svg("g", { id: "keep-out-zones" }));
    zones.forEach((z, i) => {
      const zone = zoneGroup.appendChild(svg("path", { id: `keep-out-${i}`, d: ring(z.ring), class: "keep-out" }));
      zone.appendChild(svg("title", {}, `keep-out zone ${i}: ${z.name}`));
      const c = z.ring.map(toUV).reduce((a, q) => [a[0] + q[0] / z.ring.length, a[1] + q[1] / z.ring.length], [0, 0]);
      zoneGroup.appendChild(svg("text", { x: X(c[0]), y: Y(c[1]) + 4, "text-anchor": "middle", class: "label keep-out-name" }, z.name));
    });

    // the start footprint, the head and rear loci, the path of P
    const foot = plot.appendChild(svg("path", { id: "start-footprint", d: ring(shaped(startFoot.corners)), class: "start-footprint" }));
    foot.appendChild(svg("title", {}, "vehicle body at the start"));
    const nTransition = steps.filter((s) => s.section === "transition").length;
    if (steps.length) {
      plot.appendChild(svg("path", { id: "head-locus", d: line(heads), class: "locus head" }));
      plot.appendChild(svg("path", { id: "rear-locus", d: line(rears), class: "locus rear" }));
      plot.appendChild(svg("path", { id: "path-transition", d: line(poses.slice(0, nTransition + 1)), class: "path-p" }));
    }
    if (nTransition < steps.length) {
      plot.appendChild(svg("path", { id: "path-follow-on", d: line(poses.slice(nTransition)), class: "path-p follow-on" }));
    }
    const dots = plot.appendChild(svg("g", { class: "dots" }));
    const startDot = dots.appendChild(svg("circle", { cx: pt(poses[0]).split(",")[0], cy: pt(poses[0]).split(",")[1], r: 5, class: "start-dot" }));
    startDot.appendChild(svg("title", {}, `start: x ${fmt(start.x_m, 3)} m, y ${fmt(start.y_m, 3)} m, heading ${fmt(start.heading_deg, 2)}°`));
    for (const s of steps) {
      const [cx, cy] = pt([s.pose.x_m, s.pose.y_m]).split(",");
      const dot = dots.appendChild(svg("circle", { cx, cy, r: 3.2, "data-index": s.index, class: `step-dot ${s.section === "follow_on" ? "follow-on" : "transition"}` }));
      dot.appendChild(svg("title", {}, `step ${s.index} (${s.section}): x ${fmt(s.pose.x_m, 3)} m, y ${fmt(s.pose.y_m, 3)} m, heading ${fmt(s.pose.heading_deg, 2)}°`));
    }

    // labels: start, end of transition, the corridor
    const labels = root.appendChild(svg("g", { class: "labels" }));
    const label = (p, text, dx, dy, anchor) => {
      const [x, y] = pt(p).split(",").map(Number);
      labels.appendChild(svg("text", { x: x + dx, y: y + dy, "text-anchor": anchor || "start", class: "label" }, text));
    };
    label(poses[0], "start", 8, -8);
    if (steps.length) label(poses[nTransition], "on line", 6, 16);
    label(heads[0], "head", 6, -6);
    label(rears[0], "rear", 6, -6);

    // the overcut on each side, labelled inside the corridor beside where it is
    for (const [side, key, name] of [[1, "overcut_left_m2", "left"], [-1, "overcut_right_m2", "right"]]) {
      if (!m || !frame || !(m[key] > 0.0005)) continue;
      const out = swept.flat().map(frame.toSD).filter(([, d]) => side * d > frame.half + 1e-6);
      if (!out.length) continue;
      const sMid = out.reduce((a, p) => a + p[0], 0) / out.length;
      const inset = Math.min(frame.half * 0.5, 16 / k);
      const [x, y] = pt(frame.toXY([sMid, side * (frame.half - inset)])).split(",").map(Number);
      labels.appendChild(svg("text", { x, y: y + 4, "text-anchor": "middle", class: "label warn", id: `label-overcut-${name}` },
        `overcut ${name} ${fmt(m[key], 3)} m²`));
    }

    // mine-frame compass in the roadway view (at the start's chainage, where the roadway turns)
    if (along) {
      const c = root.appendChild(svg("g", { class: "compass", "aria-hidden": "true" }));
      const cx = left + plotW - 40, cy = pad.t + 40;
      const o = frame.toXY([frame.toSD(poses[0])[0], 0]);
      const o0 = frame.toSD(o);
      const arrow = (vec, name) => {
        const q1 = frame.toSD([o[0] + vec[0], o[1] + vec[1]]);
        const q = [q1[0] - o0[0], q1[1] - o0[1]];
        const x2 = cx + q[0] * 22, y2 = cy - q[1] * 22;
        c.appendChild(svg("line", { x1: cx, y1: cy, x2, y2 }));
        c.appendChild(svg("circle", { cx: x2, cy: y2, r: 2.2 }));
        c.appendChild(svg("text", { x: cx + q[0] * 32, y: cy - q[1] * 32 + 4, "text-anchor": "middle" }, name));
      };
      c.appendChild(svg("circle", { cx, cy, r: 30, class: "compass-bg" }));
      arrow([0, 1], "N");
      arrow([1, 0], "E");
    }
    if (!plan) {
      const text = frame
        ? "No plan: the start and the corridor only (see the problem above)"
        : "No plan: the start and the zones only; a roadway with bends is drawn from a plan's answer";
      labels.appendChild(svg("text", { x: left + plotW / 2, y: pad.t + 22, "text-anchor": "middle", class: "label no-plan" }, text));
    }
    const what = plan ? "Plan over the corridor" : frame ? "Start and corridor" : "Start";
    $("drawing-caption").textContent = along
      ? `${what}, drawn along the roadway (${frame.curved ? "unrolled: the centre line straightened, " : ""}left of the centre line up)`
      : `${what}, mine frame (north up, east right)`;
  }

  // --- start -----------------------------------------------------------------------------------

  function init() {
    setState("idle");
    try {
      const key = sessionStorage.getItem(KEY_STORAGE);
      if (key) $("api_key").value = key;
    } catch (_) { /* storage may be off */ }
    const params = new URLSearchParams(location.search);
    prefill(params);
    $("plan-form").addEventListener("submit", (event) => {
      event.preventDefault();
      submitPlan();
    });
    $("example-bend").addEventListener("click", () => {
      $("roadway_json").value = JSON.stringify(EXAMPLE_BEND, null, 1);
      $("status").textContent = "A 30 m right bend 5 m ahead of the worked start; press Plan.";
    });
    $("example-zone").addEventListener("click", () => {
      $("keep_out_json").value = JSON.stringify(EXAMPLE_ZONE, null, 1);
      $("status").textContent = "A keep-out zone beside the corridor; press Plan.";
    });
    $("orientation").addEventListener("change", () => {
      render();
      const params = formQuery();
      history.replaceState(null, "", `?${params}`);
    });
    if (["1", "true", "yes"].includes((params.get("submit") || "").toLowerCase())) submitPlan();
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
