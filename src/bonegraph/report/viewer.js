// report.html's 3D viewer (bonegraph/report/viewer.py embeds this file, three.js and the scene).
// Everything it needs is in the page: the compressed payloads are inflated with DecompressionStream,
// three.js is loaded from blob: URLs, so the page makes no request but data: and blob: ones.
(async () => {
  "use strict";
  const root = document.getElementById("viewer");
  const status = root.querySelector(".viewer-status");
  const host = root.querySelector(".viewer-canvas");
  const panel = root.querySelector(".viewer-panel");

  function fail(error) {
    root.dataset.state = "error";
    status.textContent = "The 3D view could not be shown: " + error.message;
    console.error("bonegraph viewer: " + error.message);
  }

  async function inflate(id) {
    const text = document.getElementById(id).textContent.trim();
    const packed = await (await fetch("data:application/octet-stream;base64," + text)).blob();
    return new Response(packed.stream().pipeThrough(new DecompressionStream("deflate"))).arrayBuffer();
  }

  function moduleUrl(source) {
    return URL.createObjectURL(new Blob([source], { type: "text/javascript" }));
  }

  async function loadThree() {
    const threeUrl = moduleUrl(await inflate("viewer-three"));
    const THREE = await import(threeUrl);
    const controls = new TextDecoder().decode(await inflate("viewer-controls"));
    if (!controls.includes("from 'three'")) throw new Error("OrbitControls does not import 'three'");
    const { OrbitControls } = await import(moduleUrl(controls.replaceAll("from 'three'", `from '${threeUrl}'`)));
    return { THREE, OrbitControls };
  }

  // One mesh's arrays, checked: a broken payload stops here with the mesh's name.
  function meshArrays(buffer, mesh) {
    const view = (key, Type) => {
      const [offset, count] = mesh.arrays[key];
      if (offset % 4 || offset + 4 * count > buffer.byteLength) throw new Error(`${mesh.name}: ${key} lies outside the data`);
      return new Type(buffer, offset, count);
    };
    const position = view("position", Float32Array);
    const index = view("index", Uint32Array);
    const n = position.length / 3;
    if (position.length % 3 || index.length % 3 || index.length === 0) throw new Error(`${mesh.name}: not a triangle mesh`);
    for (let i = 0; i < position.length; i++) if (!Number.isFinite(position[i])) throw new Error(`${mesh.name}: vertex ${Math.floor(i / 3)} is not finite`);
    for (let i = 0; i < index.length; i++) if (index[i] >= n) throw new Error(`${mesh.name}: face ${Math.floor(i / 3)} names vertex ${index[i]} of ${n}`);
    const scalars = {};
    for (const key of ["gap", "deviation", "overlap"]) {
      if (!(key in mesh.arrays)) continue;
      scalars[key] = view(key, Float32Array);
      if (scalars[key].length !== n) throw new Error(`${mesh.name}: ${key} has ${scalars[key].length} values for ${n} vertices`);
    }
    return { position, index, scalars };
  }

  function element(tag, attributes = {}, text = "") {
    const node = document.createElement(tag);
    for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
    if (text) node.textContent = text;
    return node;
  }

  function fieldset(title) {
    const box = element("fieldset");
    box.append(element("legend", {}, title));
    panel.append(box);
    return box;
  }

  function choice(box, type, name, value, text, checked, swatch) {
    const label = element("label");
    const input = element("input", { type, name, value });
    input.checked = checked;
    label.append(input);
    if (swatch) label.append(element("span", { class: "swatch", style: `background:${swatch}` }));
    label.append(document.createTextNode(text));
    box.append(label);
    return input;
  }

  const css = (rgb) => `rgb(${rgb.map((c) => Math.round(c * 255)).join(",")})`;

  try {
    const meta = JSON.parse(document.getElementById("viewer-scene").textContent);
    const [{ THREE, OrbitControls }, buffer] = await Promise.all([loadThree(), inflate("viewer-meshes")]);
    const width = host.clientWidth || 760;
    const height = host.clientHeight || 560;
    const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(1);
    renderer.setSize(width, height);
    renderer.setClearColor(0xffffff, 1);
    host.append(renderer.domElement);
    const scene = new THREE.Scene();
    const camera = new THREE.PerspectiveCamera(35, width / height, meta.radius / 100, meta.radius * 40);
    scene.add(camera, new THREE.AmbientLight(0xffffff, 1.2));
    const light = new THREE.DirectionalLight(0xffffff, 1.8);
    light.position.set(0.3, 0.4, 1.0);
    camera.add(light);
    const controls = new OrbitControls(camera, renderer.domElement);
    const clip = new THREE.Plane(new THREE.Vector3(1, 0, 0), 0);
    const centre = new THREE.Vector3(...meta.centre);

    const state = { stage: "after", colour: "gap", lit: true, highlight: true, explode: 0, assembly: 0, hidden: new Set() };
    const srgb = (rgb) => new THREE.Color().setRGB(rgb[0], rgb[1], rgb[2], THREE.SRGBColorSpace);

    // the assembly slider's moves, last placed first: move i runs while the slider goes from i to i + 1
    const moves = meta.assembly.map((move, i) => ({ ...move, index: i, out: new THREE.Vector3(...move.direction) }));
    const moveOf = new Map(moves.flatMap((move) => move.meshes.map((name) => [name, move])));

    const parts = meta.meshes.map((mesh) => {
      const { position, index, scalars } = meshArrays(buffer, mesh);
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute("position", new THREE.BufferAttribute(position, 3));
      geometry.setIndex(new THREE.BufferAttribute(index, 1));
      geometry.computeVertexNormals();
      geometry.setAttribute("color", new THREE.BufferAttribute(new Float32Array(position.length), 3));
      const materials = {
        lit: new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide }),
        flat: new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.DoubleSide }),
      };
      const object = new THREE.Mesh(geometry, materials.lit);
      object.name = mesh.name;
      scene.add(object);
      const direction = new THREE.Vector3(...mesh.explode);
      return { mesh, object, materials, scalars, base: srgb(mesh.color), direction, move: moveOf.get(mesh.name) };
    });

    // the colour scales as linear-light THREE.Colors, and the legend drawn from the same table
    const scales = {};
    for (const [key, scale] of Object.entries(meta.scales)) {
      scales[key] = { ...scale, linear: scale.colors.map((c) => srgb(c.map((x) => x / 255))) };
    }
    const overlapColour = srgb(meta.overlap_color);
    const step = (scale, value) => {
      const x = (value - scale.low) / (scale.high - scale.low);
      return Math.min(scale.colors.length - 1, Math.max(0, Math.floor(x * scale.colors.length)));
    };

    function paint(part) {
      const colours = part.object.geometry.getAttribute("color");
      const values = state.colour === "gap" ? part.scalars.gap : state.colour === "deviation" ? part.scalars.deviation : null;
      const scale = scales[state.colour];
      const overlap = state.stage === "before" && state.highlight ? part.scalars.overlap : null;
      for (let i = 0; i < colours.count; i++) {
        let colour = part.base;
        if (overlap && overlap[i] > 0) colour = overlapColour;
        else if (values && Number.isFinite(values[i])) {
          colour = scale.linear[step(scale, state.colour === "deviation" ? Math.abs(values[i]) : values[i])];
        }
        colours.setXYZ(i, colour.r, colour.g, colour.b);
      }
      colours.needsUpdate = true;
    }

    let frames = 0;
    function render() {
      renderer.render(scene, camera);
      frames += 1;
      if (frames === 1) {
        performance.mark("bonegraph-viewer-first-frame");
        root.dataset.state = "ready";
      }
    }

    // how far move ``move`` has come out: 0 (in place) .. 1 (its travel and the margin)
    const taken = (move) => Math.min(1, Math.max(0, state.assembly - move.index));

    function update() {
      for (const part of parts) {
        const shown = part.mesh.state === state.stage && !state.hidden.has(part.mesh.name);
        part.object.visible = shown;
        part.object.material = state.lit ? part.materials.lit : part.materials.flat;
        part.object.position.copy(part.direction).multiplyScalar(state.explode * meta.explode_mm);
        if (part.move) part.object.position.addScaledVector(part.move.out, part.move.distance_mm * taken(part.move));
        if (shown) paint(part);
      }
      drawLegend();
      render();
    }

    // -- controls panel -------------------------------------------------------------------------
    const names = [...new Set(meta.meshes.map((m) => m.name))];
    const partsBox = fieldset("Parts");
    for (const name of names) {
      const mesh = meta.meshes.find((m) => m.name === name);
      const input = choice(partsBox, "checkbox", "part", name, name, true, css(mesh.color));
      input.addEventListener("change", () => {
        if (input.checked) state.hidden.delete(name);
        else state.hidden.add(name);
        update();
      });
    }
    const hasBefore = meta.meshes.some((m) => m.state === "before");
    const stageBox = fieldset("Overlap removal");
    for (const [value, text] of [["after", "after (output)"], ["before", "before (input)"]]) {
      const input = choice(stageBox, "radio", "stage", value, text, value === "after");
      input.disabled = value === "before" && !hasBefore;
      input.addEventListener("change", () => { state.stage = value; update(); });
    }
    const highlight = choice(stageBox, "checkbox", "highlight", "overlap", "overlap regions (before)", true, css(meta.overlap_color));
    highlight.addEventListener("change", () => { state.highlight = highlight.checked; update(); });

    const colourBox = fieldset("Colour");
    for (const [value, text] of [["gap", "signed gap"], ["deviation", "deviation from the input"], ["plain", "plain (by part)"]]) {
      const input = choice(colourBox, "radio", "colour", value, text, value === "gap");
      input.addEventListener("change", () => { state.colour = value; update(); });
    }
    const lit = choice(colourBox, "checkbox", "lighting", "lit", "shading (off: colours exactly as the legend)", true);
    lit.addEventListener("change", () => { state.lit = lit.checked; update(); });
    const legend = element("div", { class: "legend" });
    const legendCanvas = element("canvas", { width: 256, height: 14 });
    const legendTicks = element("div", { class: "legend-ticks" });
    const legendTitle = element("div");
    legend.append(legendTitle, legendCanvas, legendTicks);
    colourBox.append(legend);

    function drawLegend() {
      const scale = scales[state.colour];
      legend.hidden = !scale;
      if (!scale) return;
      const context = legendCanvas.getContext("2d");
      scale.colors.forEach((c, i) => {
        context.fillStyle = `rgb(${c.join(",")})`;
        context.fillRect(i * (256 / scale.colors.length), 0, 256 / scale.colors.length, 14);
      });
      const gap = state.colour === "gap";
      legendTitle.textContent = gap ? "signed gap (mm): red = overlap, blue = gap" : "distance to the input (mm)";
      if (!gap && state.stage === "before") legendTitle.textContent += " — after removal only";
      const ticks = [scale.low, (scale.low + scale.high) / 2, scale.high];
      legendTicks.replaceChildren(...ticks.map((t) => element("span", {}, (gap && t > 0 ? "+" : "") + t.toFixed(2))));
    }

    const explodeBox = fieldset("Explode");
    const explode = element("input", { type: "range", name: "explode", min: 0, max: 100, value: 0 });
    explodeBox.append(explode);
    explode.addEventListener("input", () => { state.explode = Number(explode.value) / 100; update(); });

    if (moves.length) {
      const assemblyBox = fieldset("Assembly (last placed comes out first)");
      const slider = element("input", { type: "range", name: "assembly", min: 0, max: 100 * moves.length, value: 0 });
      const out = element("div", { class: "assembly-out" }, "all in place");
      assemblyBox.append(slider, out);
      slider.addEventListener("input", () => {
        state.assembly = Number(slider.value) / 100;
        const taking = moves.filter((move) => taken(move) > 0).map((move) => move.fragment);
        out.textContent = taking.length ? `out: ${taking.join(", ")}` : "all in place";
        update();
      });
    }

    const clipBox = fieldset("Clipping plane");
    const clipOn = choice(clipBox, "checkbox", "clip", "on", "cut the view", false);
    const clipAxis = element("select", { name: "clip-axis" });
    for (const axis of ["x", "y", "z", "view"]) clipAxis.append(element("option", { value: axis }, axis === "view" ? "facing the camera" : axis));
    const clipAt = element("input", { type: "range", name: "clip-at", min: -100, max: 100, value: 0 });
    clipBox.append(clipAxis, clipAt);
    function placeClip() {
      const normal = new THREE.Vector3();
      if (clipAxis.value === "view") camera.getWorldDirection(normal).negate();
      else normal.setComponent("xyz".indexOf(clipAxis.value), -1);
      const point = centre.clone().addScaledVector(normal, (-Number(clipAt.value) / 100) * meta.radius);
      clip.setFromNormalAndCoplanarPoint(normal, point);
      renderer.clippingPlanes = clipOn.checked ? [clip] : [];
      render();
    }
    for (const input of [clipOn, clipAxis, clipAt]) input.addEventListener("input", placeClip);

    const viewBox = fieldset("Camera");
    // an interface's view looks at its first fragment's fracture face: the counterpart is hidden
    function setView(preset) {
      for (const name of preset.hide) {
        state.hidden.add(name);
        partsBox.querySelector(`input[value="${CSS.escape(name)}"]`).checked = false;
      }
      camera.up.set(...preset.up);
      camera.position.set(...preset.position);
      controls.target.set(...preset.target);
      controls.update();
      if (preset.hide.length) update();
      else render();
    }
    for (const preset of meta.presets) {
      const title = preset.hide.length ? `${preset.name.split("|")[0]}'s fracture face (${preset.hide.join(", ")} hidden)` : `${preset.name} view`;
      const button = element("button", { type: "button", "data-view": preset.name, title }, preset.name);
      button.addEventListener("click", () => setView(preset));
      viewBox.append(button);
    }

    // -- measure: two clicks on visible surfaces, the distance in the assembled position ----------
    const measureBox = fieldset("Measure");
    const measureOn = choice(measureBox, "checkbox", "measure", "on", "click two surface points", false);
    const readout = element("div", { class: "measure-readout" }, "–");
    measureBox.append(readout);
    const picks = [];
    const markerGeometry = new THREE.SphereGeometry(meta.radius / 150, 12, 8);
    const markerMaterial = new THREE.MeshBasicMaterial({ color: 0x000000 });
    const line = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x000000 }));
    scene.add(line);
    const raycaster = new THREE.Raycaster();
    let pressed = null;

    function pick(event) {
      const box = renderer.domElement.getBoundingClientRect();
      const pointer = new THREE.Vector2(((event.clientX - box.left) / box.width) * 2 - 1, -((event.clientY - box.top) / box.height) * 2 + 1);
      raycaster.setFromCamera(pointer, camera);
      const visible = parts.filter((p) => p.object.visible).map((p) => p.object);
      const hits = raycaster.intersectObjects(visible, false).filter((h) => !clipOn.checked || clip.distanceToPoint(h.point) >= 0);
      if (!hits.length) return;
      const hit = hits[0];
      if (picks.length === 2) for (const old of picks.splice(0)) old.marker.removeFromParent();
      const local = hit.object.worldToLocal(hit.point.clone());
      const marker = new THREE.Mesh(markerGeometry, markerMaterial);
      marker.position.copy(local);
      hit.object.add(marker);
      picks.push({ marker, local });
      drawMeasure();
    }

    function drawMeasure() {
      const ends = picks.map((p) => p.marker.getWorldPosition(new THREE.Vector3()));
      line.geometry.setFromPoints(ends.length === 2 ? ends : []);
      // a part's only transform is its explode and assembly shift, so its local point is the assembled position
      readout.textContent = picks.length === 2 ? `${picks[0].local.distanceTo(picks[1].local).toFixed(2)} mm` : picks.length ? "one point: click another" : "–";
      readout.dataset.mm = picks.length === 2 ? picks[0].local.distanceTo(picks[1].local).toFixed(4) : "";
      render();
    }
    measureOn.addEventListener("change", () => {
      if (!measureOn.checked) for (const old of picks.splice(0)) old.marker.removeFromParent();
      drawMeasure();
    });
    renderer.domElement.addEventListener("pointerdown", (event) => { pressed = [event.clientX, event.clientY]; });
    renderer.domElement.addEventListener("pointerup", (event) => {
      const still = pressed && Math.hypot(event.clientX - pressed[0], event.clientY - pressed[1]) < 4;
      if (measureOn.checked && still) pick(event);
      pressed = null;
    });

    const credit = element("p", {}, meta.library);
    credit.style.fontSize = ".8em";
    panel.append(credit);

    controls.addEventListener("change", () => {
      if (picks.length) line.geometry.setFromPoints(picks.length === 2 ? picks.map((p) => p.marker.getWorldPosition(new THREE.Vector3())) : []);
      if (clipOn.checked && clipAxis.value === "view") placeClip();
      else render();
    });
    window.bonegraphViewer = {
      canvas: renderer.domElement,
      get frames() { return frames; },
      setView: (name) => setView(meta.presets.find((p) => p.name === name)),
      // [x, y, z] mm: how far the output mesh ``name`` is shifted from its assembled position
      shift: (name) => parts.find((p) => p.mesh.name === name && p.mesh.state === "after").object.position.toArray(),
      // viewport coordinates (CSS px) of a point of the assembled scene, for tests and scripts
      project(x, y, z) {
        const p = new THREE.Vector3(x, y, z).project(camera);
        const box = renderer.domElement.getBoundingClientRect();
        return [box.left + ((p.x + 1) / 2) * box.width, box.top + ((1 - p.y) / 2) * box.height];
      },
      // the legend's pixel for ``value`` of the scale shown
      legendColour(value) {
        const scale = scales[state.colour];
        const x = Math.min(255, Math.floor((step(scale, value) + 0.5) * (256 / scale.colors.length)));
        return Array.from(legendCanvas.getContext("2d").getImageData(x, 7, 1, 1).data.slice(0, 3));
      },
    };
    setView(meta.presets[0]);
    update();
  } catch (error) {
    fail(error);
  }
})();
