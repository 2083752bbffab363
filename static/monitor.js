// The researcher's monitor page: a long participant list is fetched only when it is unfolded
// (a view of a large study stays a few kilobytes); it stays unfolded through the page's refresh.
(function () {
  "use strict";
  var list = document.getElementById("participants-list");
  if (!list || !list.dataset.src) return;
  var key = "leaderid-participants-open:" + location.pathname;
  var loaded = false;

  function load() {
    if (loaded) return;
    loaded = true;
    var body = document.getElementById("participants-body");
    body.setAttribute("aria-busy", "true");
    fetch(list.dataset.src + "?fragment=1", {credentials: "same-origin"})
      .then(function (response) {
        if (!response.ok) throw new Error("the server answered " + response.status);
        return response.text();
      })
      .then(function (html) {
        body.innerHTML = html;
        body.removeAttribute("aria-busy");
      })
      .catch(function (err) {
        loaded = false;
        body.removeAttribute("aria-busy");
        body.textContent = "The participant list could not be loaded (" + err.message +
          "); fold and unfold to try again, or download participants.csv.";
      });
  }

  list.addEventListener("toggle", function () {
    try { sessionStorage.setItem(key, list.open ? "1" : "0"); } catch (e) { /* private mode */ }
    if (list.open) load();
  });
  var remembered = null;
  try { remembered = sessionStorage.getItem(key); } catch (e) { /* private mode */ }
  if (remembered === "1") list.open = true;  // fires "toggle", which loads the list
})();
